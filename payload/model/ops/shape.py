"""RESHAPE and PAD."""

from __future__ import annotations

import numpy as np

from payload.model.graph import Kernel
from payload.model.kernels import shape
from payload.model.ops.context import Ctx


def prepare_reshape(c: Ctx) -> Kernel:
    """RESHAPE."""
    x, out = c.input(0), c.output()
    if int(np.prod(x.shape)) != int(np.prod(out.shape)):
        raise c.fail(f"cannot reshape {list(x.shape)} to {list(out.shape)}")
    out_shape = tuple(out.shape)

    def run(inputs: list[np.ndarray | None]) -> list[np.ndarray]:
        return [shape.reshape(inputs[0], out_shape)]

    return run


def prepare_pad(c: Ctx) -> Kernel:
    """PAD (with the output zero point)."""
    x, out = c.input(0), c.output()
    c.eight_bit(x)
    if x.dtype != out.dtype or c.qparams(x) != c.qparams(out):
        raise c.fail("input and output must share type, scale and zero point")
    paddings = np.asarray(c.const(1, "paddings")).astype(np.int64).reshape(-1, 2)
    if paddings.shape[0] != len(x.shape) or np.any(paddings < 0):
        raise c.fail(f"paddings {paddings.tolist()} do not fit input rank {len(x.shape)}")
    if tuple(np.array(x.shape) + paddings.sum(axis=1)) != tuple(out.shape):
        raise c.fail(f"padded shape does not match output {list(out.shape)}")
    _, zp_out = c.qparams(out)

    def run(inputs: list[np.ndarray | None]) -> list[np.ndarray]:
        return [shape.pad(inputs[0], paddings, zp_out)]

    return run
