"""PRELU, LEAKY_RELU, standalone RELU/RELU6/RELU_N1_TO_1 and LOGISTIC: exact against BUILTIN_REF."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from tflite_builder import TensorSpec, assert_exact, random_q, single_op_model

from payload.model.kernels.quant import mbqm, quantize_multiplier, single_rounding_mbqm, wrap32
from payload.model.reader import load_model

DTYPES = st.sampled_from(["int8", "uint8"])
SHAPES = st.tuples(st.just(1), st.integers(1, 16), st.integers(1, 16), st.integers(1, 8))


def _zp(rng, dtype):
    return int(rng.integers(-128, 128)) if dtype == "int8" else int(rng.integers(0, 256))


def prelu_model(rng, shape, dtype, alpha_shape=None, out_gain=(0.5, 2.0)):
    c = shape[-1]
    alpha_shape = alpha_shape or (1, 1, c)
    s_in, zp_in = float(rng.uniform(0.01, 0.1)), _zp(rng, dtype)
    s_a = float(rng.uniform(0.001, 0.01))
    zp_a = 0 if dtype == "int8" else int(rng.integers(0, 50))
    aq = random_q(rng, alpha_shape, dtype)
    s_out, zp_out = float(s_in * rng.uniform(*out_gain)), _zp(rng, dtype)
    model = single_op_model(
        "PRELU",
        [TensorSpec("x", shape, dtype, s_in, zp_in), TensorSpec("a", alpha_shape, dtype, s_a, zp_a, data=aq)],
        [TensorSpec("y", shape, dtype, s_out, zp_out)],
    )
    return model, (s_in, zp_in, s_a, zp_a, aq, s_out, zp_out)


@settings(max_examples=40, deadline=None)
@given(shape=SHAPES, dtype=DTYPES, seed=st.integers(0, 2**32 - 1))
def test_prelu_matches_reference(shape, dtype, seed):
    rng = np.random.default_rng(seed)
    model, _ = prelu_model(rng, shape, dtype)
    assert_exact(model, [random_q(rng, shape, dtype)])


def test_large_prelu_contains_ties():
    rng = np.random.default_rng(5)
    shape = (1, 128, 128, 8)
    model, (s_in, zp_in, s_a, zp_a, aq, s_out, zp_out) = prelu_model(rng, shape, "int8", out_gain=(3.0, 9.0))
    x = random_q(rng, shape, "int8")
    ref = assert_exact(model, [x])[0]
    assert ref.size >= 100_000
    d = x.astype(np.int64) - zp_in
    m1 = quantize_multiplier(float(np.float32(s_in) / np.float32(s_out)))
    m2 = quantize_multiplier(float((np.float32(s_in) * np.float32(s_a)) / np.float32(s_out)))
    prod = wrap32(d * (aq.astype(np.int64) - zp_a))
    single = np.where(d >= 0, single_rounding_mbqm(d, *m1), single_rounding_mbqm(prod, *m2)) + zp_out
    double = np.where(d >= 0, mbqm(d, *m1), mbqm(prod, *m2)) + zp_out
    assert np.array_equal(np.clip(double, -128, 127), ref)
    assert np.any(np.clip(single, -128, 127) != ref)


def leaky_model(rng, shape, dtype, alpha):
    s_in, zp_in = float(rng.uniform(0.01, 0.1)), _zp(rng, dtype)
    s_out, zp_out = float(s_in * rng.uniform(0.5, 2)), _zp(rng, dtype)
    return single_op_model(
        "LEAKY_RELU",
        [TensorSpec("x", shape, dtype, s_in, zp_in)],
        [TensorSpec("y", shape, dtype, s_out, zp_out)],
        dict(alpha=alpha),
        version=2 if dtype == "int8" else 1,
    )


@settings(max_examples=40, deadline=None)
@given(shape=SHAPES, dtype=DTYPES, alpha=st.floats(-0.99, 0.99), seed=st.integers(0, 2**32 - 1))
def test_leaky_relu_matches_reference(shape, dtype, alpha, seed):
    """alpha of either sign: LiteRT 2.3.0 passes a negative alpha multiplier straight to MBQM (spec §3.6)."""
    rng = np.random.default_rng(seed)
    assert_exact(leaky_model(rng, shape, dtype, alpha), [random_q(rng, shape, dtype)])


def test_large_leaky_relu_contains_ties():
    rng = np.random.default_rng(6)
    shape = (1, 128, 128, 8)
    model = leaky_model(rng, shape, "int8", 0.2)
    x = random_q(rng, shape, "int8")
    ref = assert_exact(model, [x])[0]
    assert ref.size >= 100_000
    g = load_model(model)
    (s_in, zp_in), (s_out, zp_out) = g.tensors[0].quant.scalar, g.tensors[1].quant.scalar
    m_id = quantize_multiplier(float(np.float32(s_in) / np.float32(s_out)))
    m_a = quantize_multiplier(float((np.float32(s_in) * np.float32(0.2)) / np.float32(s_out)))
    d = x.astype(np.int64) - zp_in
    single = np.where(d >= 0, single_rounding_mbqm(d, *m_id), single_rounding_mbqm(d, *m_a)) + zp_out
    double = np.where(d >= 0, mbqm(d, *m_id), mbqm(d, *m_a)) + zp_out
    assert np.array_equal(np.clip(double, -128, 127), ref)
    assert np.any(np.clip(single, -128, 127) != ref)


@settings(max_examples=40, deadline=None)
@given(
    shape=SHAPES,
    dtype=DTYPES,
    op=st.sampled_from(["RELU", "RELU6", "RELU_N1_TO_1"]),
    seed=st.integers(0, 2**32 - 1),
)
def test_standalone_relu_matches_reference(shape, dtype, op, seed):
    rng = np.random.default_rng(seed)
    s_in, zp_in = float(rng.uniform(0.005, 0.1)), _zp(rng, dtype)
    s_out, zp_out = float(s_in * rng.uniform(0.5, 2)), _zp(rng, dtype)
    version = 2 if dtype == "int8" and op != "RELU_N1_TO_1" else 1
    model = single_op_model(
        op,
        [TensorSpec("x", shape, dtype, s_in, zp_in)],
        [TensorSpec("y", shape, dtype, s_out, zp_out)],
        version=version,
    )
    assert_exact(model, [random_q(rng, shape, dtype)])


@settings(max_examples=40, deadline=None)
@given(dtype=DTYPES, s_in=st.floats(0.001, 0.5), seed=st.integers(0, 2**32 - 1))
def test_logistic_matches_reference_on_every_input_value(dtype, s_in, seed):
    """All 256 input codes at once, so the whole lookup table is compared."""
    rng = np.random.default_rng(seed)
    zp_in = _zp(rng, dtype)
    zp_out = -128 if dtype == "int8" else 0
    model = single_op_model(
        "LOGISTIC",
        [TensorSpec("x", (1, 16, 16, 1), dtype, s_in, zp_in)],
        [TensorSpec("y", (1, 16, 16, 1), dtype, 1 / 256, zp_out)],
        version=2 if dtype == "int8" else 1,
    )
    lo = -128 if dtype == "int8" else 0
    x = np.arange(lo, lo + 256).astype(dtype).reshape(1, 16, 16, 1)
    assert_exact(model, [x])
