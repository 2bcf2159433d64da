"""RESIZE_BILINEAR (int8 integer kernel, uint8 float kernel) and RESIZE_NEAREST_NEIGHBOR."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from tflite_builder import TensorSpec, assert_exact, random_q, single_op_model

from payload.model.kernels.resize import bilinear_coords_int

MODES = st.sampled_from([(False, False), (True, False), (False, True)])


def resize_model(op, dtype, h, w, oh, ow, c, align, half):
    zp = 3 if dtype == "int8" else 130
    return single_op_model(
        op,
        [
            TensorSpec("x", (1, h, w, c), dtype, 0.05, zp),
            TensorSpec("size", (2,), "int32", data=np.array([oh, ow])),
        ],
        [TensorSpec("y", (1, oh, ow, c), dtype, 0.05, zp)],
        dict(align_corners=align, half_pixel_centers=half),
        version=3 if half else (2 if dtype == "int8" else 1),
    )


@settings(max_examples=50, deadline=None)
@given(
    op=st.sampled_from(["RESIZE_BILINEAR", "RESIZE_NEAREST_NEIGHBOR"]),
    dtype=st.sampled_from(["int8", "uint8"]),
    h=st.integers(1, 12),
    w=st.integers(1, 12),
    oh=st.integers(1, 30),
    ow=st.integers(1, 30),
    c=st.integers(1, 4),
    mode=MODES,
    seed=st.integers(0, 2**32 - 1),
)
def test_resize_matches_reference(op, dtype, h, w, oh, ow, c, mode, seed):
    rng = np.random.default_rng(seed)
    model = resize_model(op, dtype, h, w, oh, ow, c, *mode)
    assert_exact(model, [random_q(rng, (1, h, w, c), dtype)])


def test_large_int8_bilinear_and_single_rounding_differs():
    """x2 upsampling with half-pixel centers, >= 1e5 outputs; the (o + 2^19) >> 20 variant must differ."""
    rng = np.random.default_rng(12)
    h, w, c = 64, 64, 8
    model = resize_model("RESIZE_BILINEAR", "int8", h, w, 2 * h, 2 * w, c, False, True)
    x = random_q(rng, (1, h, w, c), "int8")
    ref = assert_exact(model, [x])[0]
    assert ref.size >= 100_000
    vy, y0, y1 = bilinear_coords_int(h, 2 * h, False, True)
    vx, x0, x1 = bilinear_coords_int(w, 2 * w, False, True)
    wy1, wx1 = (vy - y0 * 1024)[:, None, None], (vx - x0 * 1024)[None, :, None]
    q = x[0].astype(np.int64)
    o = (
        q[y0][:, x0] * (1024 - wy1) * (1024 - wx1)
        + q[y1][:, x0] * wy1 * (1024 - wx1)
        + q[y0][:, x1] * (1024 - wy1) * wx1
        + q[y1][:, x1] * wy1 * wx1
    )
    single = (o + (1 << 19)) >> 20
    assert np.any(single != ref[0])


def test_large_uint8_bilinear():
    rng = np.random.default_rng(13)
    model = resize_model("RESIZE_BILINEAR", "uint8", 50, 50, 160, 160, 4, False, False)
    ref = assert_exact(model, [random_q(rng, (1, 50, 50, 4), "uint8")])[0]
    assert ref.size >= 100_000
