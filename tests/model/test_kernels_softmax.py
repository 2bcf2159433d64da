"""SOFTMAX, 8-bit reference (gemmlowp fixed point): exact against BUILTIN_REF."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from tflite_builder import TensorSpec, assert_exact, random_q, single_op_model


def softmax_model(shape, dtype, s_in, zp_in, beta):
    zp_out = -128 if dtype == "int8" else 0
    return single_op_model(
        "SOFTMAX",
        [TensorSpec("x", shape, dtype, s_in, zp_in)],
        [TensorSpec("y", shape, dtype, 1 / 256, zp_out)],
        dict(beta=beta),
        version=2 if dtype == "int8" else 1,
    )


@settings(max_examples=50, deadline=None)
@given(
    shape=st.sampled_from([(1, 10), (3, 7), (1, 4, 4, 2), (1, 5, 3, 16), (2, 257), (1, 2, 2, 1)]),
    dtype=st.sampled_from(["int8", "uint8"]),
    s_in=st.floats(0.001, 1.0),
    beta=st.floats(0.1, 4.0),
    seed=st.integers(0, 2**32 - 1),
)
def test_softmax_matches_reference(shape, dtype, s_in, beta, seed):
    rng = np.random.default_rng(seed)
    zp_in = int(rng.integers(-128, 128)) if dtype == "int8" else int(rng.integers(0, 256))
    assert_exact(softmax_model(shape, dtype, s_in, zp_in, beta), [random_q(rng, shape, dtype)])


def test_large_two_class_segmentation_softmax():
    """The U-Net head: [1, 256, 256, 2] int8, >= 1e5 outputs."""
    rng = np.random.default_rng(1)
    shape = (1, 256, 256, 2)
    ref = assert_exact(softmax_model(shape, "int8", 0.1, 3, 1.0), [random_q(rng, shape, "int8")])[0]
    assert ref.size >= 100_000
