"""FULLY_CONNECTED: int8 per-channel, int8 per-tensor and uint8, all requantized in double.

LiteRT 2.3.0's reference FC requantizes in double for per-tensor weights too (uint8 included): integer
MBQM gives +-1 mismatches on random models (measured while writing these tests; spec §3.4 says MBQM [S]).
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from tflite_builder import TensorSpec, assert_exact, random_q, single_op_model

from payload.model.kernels.quant import mbqm, quantize_multiplier, round_half_away
from payload.model.reader import load_model


def fc_model(rng, *, dtype, batch, i, o, per_channel, act, keep_dims=False, lead=None):
    s_in = float(rng.uniform(0.005, 0.1))
    zp_in = int(rng.integers(-128, 128)) if dtype == "int8" else int(rng.integers(0, 256))
    if dtype == "int8":
        w_scale = list(rng.uniform(0.001, 0.05, o)) if per_channel else float(rng.uniform(0.001, 0.05))
        w_zp, wq = 0, rng.integers(-127, 128, (o, i))
    else:
        w_scale, w_zp, wq = (
            float(rng.uniform(0.001, 0.05)),
            int(rng.integers(100, 156)),
            rng.integers(0, 256, (o, i)),
        )
        per_channel = False
    s_out = float(s_in * np.mean(w_scale) * np.sqrt(i) * rng.uniform(10, 60))
    zp_out = int(rng.integers(-20, 20)) + (0 if dtype == "int8" else 128)
    x_shape = (batch, i) if lead is None else (1, lead, i)
    y_shape = (batch, o) if lead is None else ((1, lead, o) if keep_dims else (lead, o))
    b_scale = list(s_in * np.atleast_1d(w_scale) * np.ones(o)) if per_channel else s_in * float(w_scale)
    b = TensorSpec("b", (o,), "int32", b_scale, 0, 0, rng.integers(-20000, 20000, o))
    opts = dict(fused_activation_function=act, keep_num_dims=keep_dims)
    model = single_op_model(
        "FULLY_CONNECTED",
        [
            TensorSpec("x", x_shape, dtype, s_in, zp_in),
            TensorSpec("w", wq.shape, dtype, w_scale, w_zp, 0, wq),
            b,
        ],
        [TensorSpec("y", y_shape, dtype, s_out, zp_out)],
        opts,
        version=5 if keep_dims else 4,
    )
    return model, x_shape, (s_in, zp_in, w_scale, wq, b.data, s_out, zp_out)


@settings(max_examples=40, deadline=None)
@given(
    batch=st.integers(1, 4),
    i=st.integers(1, 64),
    o=st.integers(1, 32),
    per_channel=st.booleans(),
    act=st.sampled_from(["NONE", "RELU", "RELU6"]),
    dtype=st.sampled_from(["int8", "uint8"]),
    seed=st.integers(0, 2**32 - 1),
)
def test_fully_connected_matches_reference(batch, i, o, per_channel, act, dtype, seed):
    rng = np.random.default_rng(seed)
    model, x_shape, _ = fc_model(rng, dtype=dtype, batch=batch, i=i, o=o, per_channel=per_channel, act=act)
    assert_exact(model, [random_q(rng, x_shape, dtype)])


def test_large_fc_keep_num_dims_uses_double_requantization():
    """3-D input, keep_num_dims (v5), >= 1e5 outputs: exact, and integer MBQM would differ (§3.4)."""
    rng = np.random.default_rng(11)
    model, x_shape, (s_in, zp_in, w_scale, wq, bias, s_out, zp_out) = fc_model(
        rng, dtype="int8", batch=1, i=64, o=64, per_channel=True, act="NONE", keep_dims=True, lead=2048
    )
    x = random_q(rng, x_shape, "int8")
    ref = assert_exact(model, [x])[0]
    assert ref.size >= 100_000
    acc = (x.reshape(-1, 64).astype(np.int64) - zp_in) @ wq.T + bias
    reals = np.array([(s_in * float(ws)) / s_out for ws in w_scale])
    double = np.clip(round_half_away(acc * reals) + zp_out, -128, 127).reshape(ref.shape)
    pairs = [quantize_multiplier(r) for r in reals]
    integer = np.clip(
        mbqm(acc, np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])) + zp_out, -128, 127
    ).reshape(ref.shape)
    assert np.array_equal(double, ref)
    assert np.any(integer != ref), "integer MBQM matched everywhere: the test cannot tell the paths apart"


def test_large_uint8_per_tensor_fc_is_double_not_mbqm():
    """Legacy uint8 per-tensor FC, >= 1e5 outputs: exact, and integer MBQM differs (REF uses double)."""
    rng = np.random.default_rng(0)
    model, x_shape, (s_in, zp_in, w_scale, wq, bias, s_out, zp_out) = fc_model(
        rng, dtype="uint8", batch=1, i=64, o=64, per_channel=False, act="NONE", keep_dims=True, lead=2048
    )
    x = random_q(rng, x_shape, "uint8")
    ref = assert_exact(model, [x])[0]
    assert ref.size >= 100_000
    w_zp = int(load_model(model).tensors[1].quant.zero_point[0])
    acc = (x.reshape(-1, 64).astype(np.int64) - zp_in) @ (wq - w_zp).T + bias
    m, s = quantize_multiplier(float(np.float32(s_in) * np.float32(w_scale)) / float(np.float32(s_out)))
    integer = np.clip(mbqm(acc, m, s) + zp_out, 0, 255).reshape(ref.shape)
    assert np.any(integer != ref)
