"""ADD, MUL, CONCATENATION, QUANTIZE, DEQUANTIZE: exact against BUILTIN_REF."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from tflite_builder import TensorSpec, assert_exact, random_q, single_op_model

from payload.model.kernels.quant import mbqm, quantize_multiplier, single_rounding_mbqm
from payload.model.reader import load_model

DTYPES = st.sampled_from(["int8", "uint8"])
ACTS = st.sampled_from(["NONE", "RELU", "RELU6"])


def _zp(rng, dtype):
    return int(rng.integers(-128, 128)) if dtype == "int8" else int(rng.integers(0, 256))


@st.composite
def broadcast_pair(draw):
    shape = draw(st.tuples(st.just(1), st.integers(1, 12), st.integers(1, 12), st.integers(1, 6)))
    other = tuple(d if draw(st.booleans()) else 1 for d in shape)
    return (shape, other) if draw(st.booleans()) else (other, shape)


def binary_model(rng, op, s1, s2, dtype, act, gain):
    shape = np.broadcast_shapes(s1, s2)
    a, b = float(rng.uniform(0.01, 0.1)), float(rng.uniform(0.01, 0.1))
    out = float(gain(a, b) * rng.uniform(0.5, 2))
    return single_op_model(
        op,
        [TensorSpec("a", s1, dtype, a, _zp(rng, dtype)), TensorSpec("b", s2, dtype, b, _zp(rng, dtype))],
        [TensorSpec("y", tuple(shape), dtype, out, _zp(rng, dtype))],
        dict(fused_activation_function=act),
        version=2 if dtype == "int8" else 1,
    )


@settings(max_examples=50, deadline=None)
@given(shapes=broadcast_pair(), dtype=DTYPES, act=ACTS, seed=st.integers(0, 2**32 - 1))
def test_add_matches_reference(shapes, dtype, act, seed):
    rng = np.random.default_rng(seed)
    model = binary_model(rng, "ADD", *shapes, dtype, act, lambda a, b: a + b)
    assert_exact(model, [random_q(rng, shapes[0], dtype), random_q(rng, shapes[1], dtype)])


@settings(max_examples=50, deadline=None)
@given(shapes=broadcast_pair(), dtype=DTYPES, act=ACTS, seed=st.integers(0, 2**32 - 1))
def test_mul_matches_reference(shapes, dtype, act, seed):
    rng = np.random.default_rng(seed)
    model = binary_model(rng, "MUL", *shapes, dtype, act, lambda a, b: a * b * 64)
    assert_exact(model, [random_q(rng, shapes[0], dtype), random_q(rng, shapes[1], dtype)])


def test_large_add_and_mul():
    """>= 1e5 outputs each; for MUL the single-rounding variant differs, so ties occur."""
    rng = np.random.default_rng(4)
    shape = (1, 128, 128, 8)
    for op, gain in (("ADD", lambda a, b: a + b), ("MUL", lambda a, b: a * b * 64)):
        model = binary_model(rng, op, shape, shape, "int8", "NONE", gain)
        x1, x2 = random_q(rng, shape, "int8"), random_q(rng, shape, "int8")
        ref = assert_exact(model, [x1, x2])[0]
        assert ref.size >= 100_000
        if op == "MUL":
            g = load_model(model)
            (s1, z1), (s2, z2), (so, zo) = (g.tensors[i].quant.scalar for i in range(3))
            m = quantize_multiplier(float((np.float32(s1) * np.float32(s2)) / np.float32(so)))
            p = (x1.astype(np.int64) - z1) * (x2.astype(np.int64) - z2)
            assert np.array_equal(np.clip(mbqm(p, *m) + zo, -128, 127), ref)
            assert np.any(np.clip(single_rounding_mbqm(p, *m) + zo, -128, 127) != ref)


@settings(max_examples=40, deadline=None)
@given(
    n=st.integers(1, 4),
    axis=st.integers(-4, 3),
    dtype=DTYPES,
    same=st.booleans(),
    seed=st.integers(0, 2**32 - 1),
)
def test_concatenation_matches_reference(n, axis, dtype, same, seed):
    """int8 inputs share the output quantization; uint8 inputs may differ and are requantized."""
    rng = np.random.default_rng(seed)
    base = [1, int(rng.integers(1, 8)), int(rng.integers(1, 8)), int(rng.integers(1, 6))]
    ax = axis % 4
    shapes = []
    for _ in range(n):
        s = list(base)
        s[ax] = int(rng.integers(1, 5)) if ax else 1
        shapes.append(tuple(s))
    out_shape = list(base)
    out_shape[ax] = sum(s[ax] for s in shapes)
    s_out, zp_out = 0.05, _zp(rng, dtype)
    ins = []
    for i, s in enumerate(shapes):
        if same or dtype == "int8":
            ins.append(TensorSpec(f"x{i}", s, dtype, s_out, zp_out))
        else:
            ins.append(TensorSpec(f"x{i}", s, dtype, float(rng.uniform(0.01, 0.1)), _zp(rng, dtype)))
    model = single_op_model(
        "CONCATENATION",
        ins,
        [TensorSpec("y", tuple(out_shape), dtype, s_out, zp_out)],
        dict(axis=axis),
        version=2 if dtype == "int8" else 1,
    )
    assert_exact(model, [random_q(rng, s, dtype) for s in shapes])


@settings(max_examples=40, deadline=None)
@given(src=DTYPES, dst=DTYPES, same_scale=st.booleans(), seed=st.integers(0, 2**32 - 1))
def test_quantize_requantize_matches_reference(src, dst, same_scale, seed):
    """8-bit -> 8-bit, including the uint8 <-> int8 bit-flip path of the converter's I/O ops."""
    rng = np.random.default_rng(seed)
    s_in = float(rng.uniform(0.005, 0.1))
    zp_in = _zp(rng, src)
    if same_scale and src != dst:
        s_out, zp_out = s_in, zp_in + (-128 if src == "uint8" else 128)
    else:
        s_out, zp_out = float(rng.uniform(0.005, 0.1)), _zp(rng, dst)
    shape = (1, 16, 16, 3)
    model = single_op_model(
        "QUANTIZE",
        [TensorSpec("x", shape, src, s_in, zp_in)],
        [TensorSpec("y", shape, dst, s_out, zp_out)],
        version=2,
    )
    assert_exact(model, [random_q(rng, shape, src)])


@settings(max_examples=40, deadline=None)
@given(dst=DTYPES, seed=st.integers(0, 2**32 - 1))
def test_quantize_float_matches_reference(dst, seed):
    rng = np.random.default_rng(seed)
    s, zp = float(rng.uniform(0.005, 0.1)), _zp(rng, dst)
    shape = (1, 8, 8, 4)
    # include exact halves of the scale so that ties are exercised
    x = (rng.integers(-600, 600, shape) * np.float32(s) / 2).astype(np.float32)
    # (values whose quotient overflows int32 are C++ UB: x86 wraps them to INT32_MIN, we saturate;
    # see docs/kernels.md, so they are kept within int32 here)
    x.ravel()[:8] = [0.0, -0.0, 1e6 * s, -1e6 * s, s / 2, -s / 2, 1.5 * s, -2.5 * s]
    model = single_op_model(
        "QUANTIZE", [TensorSpec("x", shape, "float32")], [TensorSpec("y", shape, dst, s, zp)], version=1
    )
    assert_exact(model, [x])


@settings(max_examples=30, deadline=None)
@given(src=DTYPES, seed=st.integers(0, 2**32 - 1))
def test_dequantize_matches_reference(src, seed):
    rng = np.random.default_rng(seed)
    shape = (1, 16, 16, 1)
    model = single_op_model(
        "DEQUANTIZE",
        [TensorSpec("x", shape, src, float(rng.uniform(1e-4, 1)), _zp(rng, src))],
        [TensorSpec("y", shape, "float32")],
        version=2,
    )
    lo = -128 if src == "int8" else 0
    assert_exact(model, [np.arange(lo, lo + 256).astype(src).reshape(shape)])
