"""RESHAPE and PAD: exact against BUILTIN_REF."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from tflite_builder import TensorSpec, assert_exact, random_q, single_op_model


@settings(max_examples=30, deadline=None)
@given(
    dtype=st.sampled_from(["int8", "uint8"]),
    dims=st.lists(st.integers(1, 6), min_size=1, max_size=4),
    seed=st.integers(0, 2**32 - 1),
)
def test_reshape_matches_reference(dtype, dims, seed):
    rng = np.random.default_rng(seed)
    shape = tuple(dims)
    new = (int(np.prod(shape)),) if rng.integers(2) else (1, int(np.prod(shape)), 1)
    model = single_op_model(
        "RESHAPE",
        [TensorSpec("x", shape, dtype, 0.1, 2), TensorSpec("s", (len(new),), "int32", data=np.array(new))],
        [TensorSpec("y", new, dtype, 0.1, 2)],
        dict(new_shape=list(new)),
    )
    assert_exact(model, [random_q(rng, shape, dtype)])


@settings(max_examples=30, deadline=None)
@given(
    dtype=st.sampled_from(["int8", "uint8"]),
    pads=st.lists(st.tuples(st.integers(0, 3), st.integers(0, 3)), min_size=4, max_size=4),
    seed=st.integers(0, 2**32 - 1),
)
def test_pad_fills_with_output_zero_point(dtype, pads, seed):
    rng = np.random.default_rng(seed)
    pads[0] = (0, 0)
    shape = (1, 5, 4, 3)
    out = tuple(int(d + a + b) for d, (a, b) in zip(shape, pads, strict=True))
    zp = int(rng.integers(-128, 128)) if dtype == "int8" else int(rng.integers(0, 256))
    model = single_op_model(
        "PAD",
        [TensorSpec("x", shape, dtype, 0.1, zp), TensorSpec("p", (4, 2), "int32", data=np.array(pads))],
        [TensorSpec("y", out, dtype, 0.1, zp)],
        version=2 if dtype == "int8" else 1,
    )
    assert_exact(model, [random_q(rng, shape, dtype)])
