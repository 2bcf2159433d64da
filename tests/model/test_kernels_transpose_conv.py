"""TRANSPOSE_CONV v3/v4 (scatter-and-crop, optional bias, fused activation): exact against BUILTIN_REF."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from tflite_builder import TensorSpec, assert_exact, random_q, single_op_model

from payload.model.kernels.conv import out_size
from payload.model.kernels.quant import mbqm, quantize_multiplier, single_rounding_mbqm
from payload.model.reader import load_model


def tconv_model(rng, *, dtype, h, w, ci, co, k, s, padding, act, bias):
    kh, kw = k
    # pick an output size whose forward conv gives back (h, w)
    oh = [n for n in range(1, h * s[0] + kh + 1) if out_size(n, kh, s[0], 1, padding) == h][-1]
    ow = [n for n in range(1, w * s[1] + kw + 1) if out_size(n, kw, s[1], 1, padding) == w][-1]
    s_in = float(rng.uniform(0.005, 0.1))
    zp_in = int(rng.integers(-128, 128)) if dtype == "int8" else int(rng.integers(0, 256))
    if dtype == "int8":
        w_scale, w_zp = list(rng.uniform(0.001, 0.05, co)), 0
        wq = rng.integers(-127, 128, (co, kh, kw, ci))
    else:
        w_scale, w_zp = float(rng.uniform(0.001, 0.05)), int(rng.integers(100, 156))
        wq = rng.integers(0, 256, (co, kh, kw, ci))
    s_out = float(s_in * np.mean(w_scale) * np.sqrt(ci * kh * kw) * rng.uniform(10, 60))
    zp_out = int(rng.integers(-20, 20)) + (0 if dtype == "int8" else 128)
    b = None
    if bias:
        b = TensorSpec(
            "b",
            (co,),
            "int32",
            list(s_in * np.atleast_1d(w_scale) * np.ones(co)) if dtype == "int8" else s_in * w_scale,
            0,
            0,
            rng.integers(-20000, 20000, co),
        )
    opts = dict(padding=padding, stride_h=s[0], stride_w=s[1])
    version = 3
    if act != "NONE":
        opts["fused_activation_function"] = act
        version = 4
    model = single_op_model(
        "TRANSPOSE_CONV",
        [
            TensorSpec("shape", (4,), "int32", data=np.array([1, oh, ow, co])),
            TensorSpec("w", wq.shape, dtype, w_scale, w_zp, 0, wq),
            TensorSpec("x", (1, h, w, ci), dtype, s_in, zp_in),
            b,
        ],
        [TensorSpec("y", (1, oh, ow, co), dtype, s_out, zp_out)],
        opts,
        version=version,
    )
    return model


@settings(max_examples=40, deadline=None)
@given(
    h=st.integers(1, 12),
    w=st.integers(1, 12),
    ci=st.integers(1, 10),
    co=st.integers(1, 10),
    k=st.tuples(st.integers(1, 5), st.integers(1, 5)),
    s=st.tuples(st.integers(1, 3), st.integers(1, 3)),
    padding=st.sampled_from(["SAME", "VALID"]),
    act=st.sampled_from(["NONE", "RELU", "RELU6"]),
    dtype=st.sampled_from(["int8", "uint8"]),
    bias=st.booleans(),
    seed=st.integers(0, 2**32 - 1),
)
def test_transpose_conv_matches_reference(h, w, ci, co, k, s, padding, act, dtype, bias, seed):
    rng = np.random.default_rng(seed)
    model = tconv_model(
        rng, dtype=dtype, h=h, w=w, ci=ci, co=co, k=k, s=s, padding=padding, act=act, bias=bias
    )
    assert_exact(model, [random_q(rng, (1, h, w, ci), dtype)])


def test_large_transpose_conv_unet_decoder():
    """The U-Net decoder shape (k=3, s=2, SAME, int8 per-channel), >= 1e5 outputs, with rounding ties."""
    rng = np.random.default_rng(3)
    model = tconv_model(
        rng, dtype="int8", h=64, w=64, ci=16, co=8, k=(3, 3), s=(2, 2), padding="SAME", act="NONE", bias=True
    )
    x = random_q(rng, (1, 64, 64, 16), "int8")
    ref = assert_exact(model, [x])[0]
    assert ref.size >= 100_000
    # independent scatter-and-crop (spec §3.3) in int64, then both rounding variants
    g = load_model(model)
    w, b, y = g.tensors[1], g.tensors[3], g.tensors[4]
    s_in, zp_in = g.tensors[2].quant.scalar
    s_out, zp_out = y.quant.scalar
    wq = w.data.astype(np.int64)
    full = np.zeros((63 * 2 + 3, 63 * 2 + 3, 8), np.int64)
    xs = x[0].astype(np.int64) - zp_in
    for ky in range(3):
        for kx in range(3):
            full[ky : ky + 127 : 2, kx : kx + 127 : 2] += xs @ wq[:, ky, kx, :].T
    pad = max(0, (64 - 1) * 2 + 3 - 128) // 2
    acc = full[pad : pad + 128, pad : pad + 128] + b.data.astype(np.int64)
    pairs = [quantize_multiplier(float(s_in) * float(ws) / float(s_out)) for ws in w.quant.scale]
    m, sh = np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])
    assert np.array_equal(np.clip(mbqm(acc, m, sh) + zp_out, -128, 127), ref[0])
    assert np.any(np.clip(single_rounding_mbqm(acc, m, sh) + zp_out, -128, 127) != ref[0])
