"""MAX_POOL_2D and AVERAGE_POOL_2D."""

from __future__ import annotations

import numpy as np

from payload.model.graph import Kernel
from payload.model.kernels import pool
from payload.model.ops.context import Ctx
from payload.model.ops.conv import geometry


def prepare_pool(c: Ctx) -> Kernel:
    """MAX_POOL_2D and AVERAGE_POOL_2D."""
    x, out = c.input(0), c.output()
    c.eight_bit(x)
    if x.dtype != out.dtype or c.qparams(x) != c.qparams(out):
        raise c.fail("input and output must share type, scale and zero point")
    if len(x.shape) != 4 or len(out.shape) != 4 or out.shape[3] != x.shape[3]:
        raise c.fail(
            f"expected 4-D input and output with equal depth, got {list(x.shape)} -> {list(out.shape)}"
        )
    kh, kw = int(c.opt("filter_height", 1)), int(c.opt("filter_width", 1))
    if min(kh, kw) < 1:
        raise c.fail(f"filter size {kh}x{kw} is invalid")
    stride, _, out_hw, pad = geometry(c, x.shape[1:3], (kh, kw), out, dilation=False)
    lo, hi = c.activation(out)
    geo = dict(kernel=(kh, kw), stride=stride, pad=pad, out_hw=out_hw)
    if c.op.opcode == "MAX_POOL_2D":

        def run_max(inputs: list[np.ndarray | None]) -> list[np.ndarray]:
            return [pool.max_pool2d(inputs[0], lo=lo, hi=hi, **geo)]

        return run_max
    counts = pool.pool_counts(x.shape[1:3], **geo)

    def run_avg(inputs: list[np.ndarray | None]) -> list[np.ndarray]:
        return [pool.avg_pool2d(inputs[0], counts=counts, lo=lo, hi=hi, **geo)]

    return run_avg
