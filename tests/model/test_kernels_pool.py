"""MAX_POOL_2D and AVERAGE_POOL_2D: padding skipped / not counted, rounding of the average, clamps."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from tflite_builder import TensorSpec, assert_exact, random_q, single_op_model

from payload.model.kernels.conv import out_size


def pool_model(op, *, dtype, h, w, c, k, s, padding, act, scale=0.05, zp=3):
    oh, ow = out_size(h, k[0], s[0], 1, padding), out_size(w, k[1], s[1], 1, padding)
    return single_op_model(
        op,
        [TensorSpec("x", (1, h, w, c), dtype, scale, zp)],
        [TensorSpec("y", (1, oh, ow, c), dtype, scale, zp)],
        dict(
            padding=padding,
            stride_h=s[0],
            stride_w=s[1],
            filter_height=k[0],
            filter_width=k[1],
            fused_activation_function=act,
        ),
        version=2 if dtype == "int8" else 1,
    )


@settings(max_examples=50, deadline=None)
@given(
    op=st.sampled_from(["MAX_POOL_2D", "AVERAGE_POOL_2D"]),
    dtype=st.sampled_from(["int8", "uint8"]),
    h=st.integers(5, 20),
    w=st.integers(5, 20),
    c=st.integers(1, 6),
    k=st.tuples(st.integers(1, 5), st.integers(1, 5)),
    s=st.tuples(st.integers(1, 3), st.integers(1, 3)),
    padding=st.sampled_from(["SAME", "VALID"]),
    act=st.sampled_from(["NONE", "RELU", "RELU6"]),
    seed=st.integers(0, 2**32 - 1),
)
def test_pool_matches_reference(op, dtype, h, w, c, k, s, padding, act, seed):
    rng = np.random.default_rng(seed)
    model = pool_model(op, dtype=dtype, h=h, w=w, c=c, k=k, s=s, padding=padding, act=act)
    assert_exact(model, [random_q(rng, (1, h, w, c), dtype)])


def test_large_average_pool_with_even_windows():
    """Even window sizes make exact halves (ties) common; >= 1e5 outputs."""
    rng = np.random.default_rng(2)
    model = pool_model(
        "AVERAGE_POOL_2D", dtype="int8", h=130, w=130, c=8, k=(2, 2), s=(1, 1), padding="SAME", act="NONE"
    )
    ref = assert_exact(model, [random_q(rng, (1, 130, 130, 8), "int8")])[0]
    assert ref.size >= 100_000
