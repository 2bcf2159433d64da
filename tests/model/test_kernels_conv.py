"""CONV_2D and DEPTHWISE_CONV_2D: exact against LiteRT BUILTIN_REF on random geometry and quantization."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from tflite_builder import TensorSpec, assert_exact, random_q, run_emulator, run_reference, single_op_model

from payload.model.kernels.conv import accumulator_dtype
from payload.model.kernels.quant import mbqm, quantize_multiplier, single_rounding_mbqm
from payload.model.reader import load_model

ACTS = st.sampled_from(["NONE", "RELU", "RELU6", "RELU_N1_TO_1"])


def out_len(n: int, k: int, s: int, d: int, padding: str) -> int:
    eff = (k - 1) * d + 1
    return -(-n // s) if padding == "SAME" else (n - eff) // s + 1


def conv_model(rng, *, dtype, h, w, ci, co, k, s, d, padding, act, depthwise=False, mult=1, bias=True):
    """A single CONV_2D / DEPTHWISE_CONV_2D model with random weights and quantization."""
    kh, kw = k
    zp_in = int(rng.integers(-128, 128)) if dtype == "int8" else int(rng.integers(0, 256))
    s_in = float(rng.uniform(0.005, 0.1))
    oc = ci * mult if depthwise else co
    if dtype == "int8":
        w_scale = list(rng.uniform(0.001, 0.05, oc))
        w_zp = 0
        wq = rng.integers(-127, 128, (1, kh, kw, oc) if depthwise else (oc, kh, kw, ci))
    else:
        w_scale = float(rng.uniform(0.001, 0.05))
        w_zp = int(rng.integers(100, 156))
        wq = rng.integers(0, 256, (1, kh, kw, oc) if depthwise else (oc, kh, kw, ci))
    oh, ow = out_len(h, kh, s[0], d[0], padding), out_len(w, kw, s[1], d[1], padding)
    taps = kh * kw * (1 if depthwise else ci)
    s_out = float(s_in * np.mean(w_scale) * np.sqrt(taps) * rng.uniform(20, 80))
    zp_out = int(rng.integers(-20, 20)) + (0 if dtype == "int8" else 128)
    tensors = [
        TensorSpec("x", (1, h, w, ci), dtype, s_in, zp_in),
        TensorSpec("w", wq.shape, dtype, w_scale, w_zp, 3 if depthwise else 0, wq),
    ]
    if bias:
        b_scale = list(s_in * np.atleast_1d(w_scale) * np.ones(oc)) if dtype == "int8" else s_in * w_scale
        values = rng.integers(-20000, 20000, oc) * (0 if bias == "zero" else 1)  # "zero": same draws, bias 0
        tensors.append(TensorSpec("b", (oc,), "int32", b_scale, 0, 0, values))
    else:
        tensors.append(None)
    y = TensorSpec("y", (1, oh, ow, oc), dtype, s_out, zp_out)
    opts = dict(
        padding=padding,
        stride_h=s[0],
        stride_w=s[1],
        dilation_h_factor=d[0],
        dilation_w_factor=d[1],
        fused_activation_function=act,
    )
    if depthwise:
        opts["depth_multiplier"] = mult
        return single_op_model("DEPTHWISE_CONV_2D", tensors, [y], opts, version=3 if dtype == "int8" else 1)
    return single_op_model("CONV_2D", tensors, [y], opts, version=3 if dtype == "int8" else 1)


@st.composite
def geometry(draw, max_hw=24):
    kh, kw = draw(st.integers(1, 5)), draw(st.integers(1, 5))
    s = (draw(st.integers(1, 3)), draw(st.integers(1, 3)))
    d = (draw(st.integers(1, 2)), draw(st.integers(1, 2)))
    padding = draw(st.sampled_from(["SAME", "VALID"]))
    h = draw(st.integers((kh - 1) * d[0] + 1, max_hw))
    w = draw(st.integers((kw - 1) * d[1] + 1, max_hw))
    return dict(h=h, w=w, k=(kh, kw), s=s, d=d, padding=padding)


@settings(max_examples=40, deadline=None)
@given(
    geo=geometry(),
    ci=st.integers(1, 12),
    co=st.integers(1, 12),
    act=ACTS,
    dtype=st.sampled_from(["int8", "uint8"]),
    bias=st.booleans(),
    seed=st.integers(0, 2**32 - 1),
)
def test_conv2d_matches_reference(geo, ci, co, act, dtype, bias, seed):
    rng = np.random.default_rng(seed)
    bias = True  # LiteRT's CONV_2D Prepare requires a bias (conv.cc: has_bias)
    model = conv_model(rng, dtype=dtype, ci=ci, co=co, act=act, bias=bias, **geo)
    assert_exact(model, [random_q(rng, (1, geo["h"], geo["w"], ci), dtype)])


@settings(max_examples=40, deadline=None)
@given(
    geo=geometry(),
    ci=st.integers(1, 8),
    mult=st.integers(1, 3),
    act=ACTS,
    dtype=st.sampled_from(["int8", "uint8"]),
    bias=st.booleans(),
    seed=st.integers(0, 2**32 - 1),
)
def test_depthwise_matches_reference(geo, ci, mult, act, dtype, bias, seed):
    rng = np.random.default_rng(seed)
    model = conv_model(rng, dtype=dtype, ci=ci, co=0, act=act, bias=bias, depthwise=True, mult=mult, **geo)
    assert_exact(model, [random_q(rng, (1, geo["h"], geo["w"], ci), dtype)])


def _naive_conv_acc(x, wq, bias, zp_in, pad, stride, out_hw):
    """Independent int64 accumulator: explicit zero-point padding and a tap loop (no BLAS)."""
    o, kh, kw, ci = wq.shape
    n, h, w, _ = x.shape
    oh, ow = out_hw
    xp = np.full((n, h + kh + pad[0], w + kw + pad[1], ci), zp_in, np.int64)
    xp[:, pad[0] : pad[0] + h, pad[1] : pad[1] + w] = x
    acc = np.zeros((n, oh, ow, o), np.int64)
    for ky in range(kh):
        for kx in range(kw):
            tap = xp[:, ky : ky + (oh - 1) * stride + 1 : stride, kx : kx + (ow - 1) * stride + 1 : stride]
            acc += (tap - zp_in) @ wq[:, ky, kx, :].T
    return acc + bias


def test_large_conv_exact_and_contains_rounding_ties():
    """>= 1e5 outputs: exact, and the single-rounding variant differs, so the test can detect it."""
    rng = np.random.default_rng(7)
    h = w = 96
    ci, co = 8, 16
    s_in, zp_in = 0.02, -5
    w_scale = rng.uniform(0.002, 0.01, co)
    wq = rng.integers(-127, 128, (co, 3, 3, ci))
    bias = rng.integers(-3000, 3000, co)
    s_out, zp_out = 0.05, 3
    model = single_op_model(
        "CONV_2D",
        [
            TensorSpec("x", (1, h, w, ci), "int8", s_in, zp_in),
            TensorSpec("w", wq.shape, "int8", list(w_scale), 0, 0, wq),
            TensorSpec("b", (co,), "int32", list(s_in * w_scale), 0, 0, bias),
        ],
        [TensorSpec("y", (1, h, w, co), "int8", s_out, zp_out)],
        dict(padding="SAME", stride_h=1, stride_w=1, dilation_h_factor=1, dilation_w_factor=1),
        version=3,
    )
    x = random_q(rng, (1, h, w, ci), "int8")
    ref = assert_exact(model, [x])[0]
    assert ref.size >= 100_000
    acc = _naive_conv_acc(x.astype(np.int64), wq, bias, zp_in, (1, 1), 1, (h, w))
    pairs = [quantize_multiplier(s_in * float(ws) / s_out) for ws in w_scale]
    m = np.array([p[0] for p in pairs])
    sh = np.array([p[1] for p in pairs])
    double = np.clip(mbqm(acc, m, sh) + zp_out, -128, 127)
    single = np.clip(single_rounding_mbqm(acc, m, sh) + zp_out, -128, 127)
    assert np.array_equal(double, ref)
    assert np.any(single != ref), "no rounding ties: the test could not tell the variants apart"


def test_large_uint8_depthwise_exact_with_ties():
    rng = np.random.default_rng(8)
    model = conv_model(
        rng,
        dtype="uint8",
        h=64,
        w=64,
        ci=16,
        co=0,
        k=(3, 3),
        s=(1, 1),
        d=(1, 1),
        padding="SAME",
        act="RELU",
        depthwise=True,
        mult=2,
    )
    x = random_q(rng, (1, 64, 64, 16), "uint8")
    ref = assert_exact(model, [x])[0]
    assert ref.size >= 100_000
    # independent accumulator: output channel ic*2 + m reads input channel ic (spec §3.2)
    g = load_model(model)
    w, b = g.tensors[1], g.tensors[2]
    (s_in, zp_in), (s_out, zp_out) = g.tensors[0].quant.scalar, g.tensors[3].quant.scalar
    wq = w.data[0].astype(np.int64) - int(w.quant.zero_point[0])
    xp = np.full((66, 66, 16), zp_in, np.int64)
    xp[1:65, 1:65] = x[0]
    xe = np.repeat(xp - zp_in, 2, axis=2)
    acc = sum(xe[ky : ky + 64, kx : kx + 64] * wq[ky, kx] for ky in range(3) for kx in range(3))
    acc = acc + b.data.astype(np.int64)
    m, sh = quantize_multiplier(float(np.float32(s_in) * w.quant.scale[0]) / float(s_out))
    lo = max(0, zp_out)  # RELU
    assert np.array_equal(np.clip(mbqm(acc, m, sh) + zp_out, lo, 255), ref[0])
    assert np.any(np.clip(single_rounding_mbqm(acc, m, sh) + zp_out, lo, 255) != ref[0])


def test_float64_fallback_for_large_weight_sums():
    """A layer whose weight sums exceed the float32-exact bound takes the float64 path and stays exact."""
    rng = np.random.default_rng(9)
    ci = 256
    model = conv_model(
        rng, dtype="uint8", h=6, w=6, ci=ci, co=4, k=(3, 3), s=(1, 1), d=(1, 1), padding="SAME", act="NONE"
    )
    w = load_model(model).tensors[1]
    wq = w.data.astype(np.int64) - int(w.quant.zero_point[0])
    assert accumulator_dtype(128, np.abs(wq).reshape(4, -1).sum(axis=1)) == np.float64
    for x in (
        random_q(rng, (1, 6, 6, ci), "uint8"),
        np.full((1, 6, 6, ci), 255, np.uint8),
        np.zeros((1, 6, 6, ci), np.uint8),
    ):
        assert_exact(model, [x])


def _no_bias_pair(seed: int, dtype: str, depthwise: bool = False):
    """The same random conv twice: without a bias input, and with an explicit all-zero bias."""
    kw = dict(dtype=dtype, h=9, w=11, ci=3, co=5, k=(3, 3), s=(1, 1), d=(1, 1), padding="SAME",
              act="NONE", depthwise=depthwise, mult=2)  # fmt: skip
    without = conv_model(np.random.default_rng(seed), bias=False, **kw)
    zero = conv_model(np.random.default_rng(seed), bias="zero", **kw)
    assert not load_model(zero).tensors[2].data.any()
    return without, zero


@pytest.mark.parametrize("dtype", ["int8", "uint8"])
@pytest.mark.parametrize("depthwise", [False, True])
def test_conv_without_bias_is_the_reference_with_a_zero_bias(dtype, depthwise):
    """A conv with no bias input (optional tensor -1) computes exactly what LiteRT's BUILTIN_REF
    computes for the same layer with an all-zero bias (LiteRT itself refuses the bias-less
    quantized CONV_2D, so the zero-bias twin is the oracle)."""
    without, zero = _no_bias_pair(11 + depthwise, dtype, depthwise)
    x = random_q(np.random.default_rng(5), (1, 9, 11, 3), dtype)
    ref = run_reference(zero, [x])[0]
    emu = run_emulator(without, [x])[0]
    assert emu.dtype == ref.dtype and np.array_equal(emu, ref)
    assert len(np.unique(ref)) > 5  # a real output, not a clamped constant


def test_conv_with_multipliers_above_one_takes_the_mbqm_fast_path_exactly():
    """Per-channel scales where some requant multipliers are > 1 (left shift) and others < 1: the
    layer leaves the folded-bias fast path for `quant.mbqm_fast`, whose rounding of ties (right
    shift, negative values) must still match LiteRT bit for bit."""
    rng = np.random.default_rng(21)
    h, w, ci, co = 48, 48, 8, 8
    s_in, s_out = 0.05, 0.01
    w_scale = [0.4, 0.001, 0.3, 0.002, 0.5, 0.0015, 0.25, 0.003]  # multipliers 2.0 .. 0.005
    wq = rng.integers(-127, 128, (co, 3, 3, ci))
    model = single_op_model(
        "CONV_2D",
        [
            TensorSpec("x", (1, h, w, ci), "int8", s_in, -3),
            TensorSpec("w", wq.shape, "int8", w_scale, 0, 0, wq),
            TensorSpec("b", (co,), "int32", [s_in * v for v in w_scale], 0, 0, rng.integers(-50, 50, co)),
        ],
        [TensorSpec("y", (1, h, w, co), "int8", s_out, 2)],
        dict(
            padding="SAME",
            stride_h=1,
            stride_w=1,
            dilation_h_factor=1,
            dilation_w_factor=1,
            fused_activation_function="NONE",
        ),
        version=3,
    )
    shifts = [quantize_multiplier(float(np.float32(s_in) * np.float32(v)) / s_out)[1] for v in w_scale]
    assert max(shifts) > 0 and min(shifts) < 0  # both kinds of channel
    ref = assert_exact(model, [random_q(rng, (1, h, w, ci), "int8")])[0]
    small = ref[..., 1::2]  # the channels with a right shift, where the tie rule matters
    assert len(np.unique(small)) > 10
