"""RESIZE_BILINEAR and RESIZE_NEAREST_NEIGHBOR."""

from __future__ import annotations

import numpy as np

from payload.model.graph import Kernel
from payload.model.kernels import resize
from payload.model.ops.context import Ctx


def _resize_common(c: Ctx):
    x, out = c.input(0), c.output()
    c.eight_bit(x)
    if len(x.shape) != 4 or len(out.shape) != 4 or x.dtype != out.dtype:
        raise c.fail("expected a 4-D input and an output of the same type")
    if (x.shape[0], x.shape[3]) != (out.shape[0], out.shape[3]):
        raise c.fail(f"output {list(out.shape)} must keep the batch and depth of input {list(x.shape)}")
    size = np.asarray(c.const(1, "size")).ravel()
    if size.size != 2 or tuple(int(v) for v in size) != tuple(out.shape[1:3]):
        raise c.fail(f"size {size.tolist()} does not match output {list(out.shape)}")
    ac, hp = bool(c.opt("align_corners", False)), bool(c.opt("half_pixel_centers", False))
    if ac and hp:
        raise c.fail("align_corners and half_pixel_centers cannot both be set")
    return x, out, ac, hp


def prepare_resize_bilinear(c: Ctx) -> Kernel:
    """RESIZE_BILINEAR."""
    x, out, ac, hp = _resize_common(c)
    (h, w), (oh, ow) = x.shape[1:3], out.shape[1:3]
    if x.dtype == np.int8:
        ys, xs = resize.bilinear_coords_int(h, oh, ac, hp), resize.bilinear_coords_int(w, ow, ac, hp)
        fn = resize.resize_bilinear_int8
    else:
        ys, xs = resize.bilinear_coords_float(h, oh, ac, hp), resize.bilinear_coords_float(w, ow, ac, hp)
        fn = resize.resize_bilinear_float

    def run(inputs: list[np.ndarray | None]) -> list[np.ndarray]:
        return [fn(inputs[0], ys, xs)]

    return run


def prepare_resize_nearest(c: Ctx) -> Kernel:
    """RESIZE_NEAREST_NEIGHBOR."""
    x, out, ac, hp = _resize_common(c)
    (h, w), (oh, ow) = x.shape[1:3], out.shape[1:3]
    ys, xs = resize.nearest_coords(h, oh, ac, hp), resize.nearest_coords(w, ow, ac, hp)

    def run(inputs: list[np.ndarray | None]) -> list[np.ndarray]:
        return [resize.resize_nearest(inputs[0], ys, xs)]

    return run
