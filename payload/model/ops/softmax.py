"""SOFTMAX; a 2-class SOFTMAX as a table over the 511 differences x0 - x1."""

from __future__ import annotations

import numpy as np

from payload.model import lut
from payload.model.graph import Kernel
from payload.model.kernels import softmax
from payload.model.kernels.quant import QRANGE
from payload.model.ops.context import Ctx


def prepare_softmax(c: Ctx) -> Kernel:
    """SOFTMAX; with 2 classes a table over x0 - x1."""
    x, out = c.input(0), c.output()
    c.eight_bit(x)
    c.same_shape(x, out)
    s_in, _ = c.qparams(x)
    s_out, zp_out = c.qparams(out)
    qmin = QRANGE[out.dtype][0]
    if abs(s_out * 256 - 1) > 1e-3 or zp_out != qmin:
        raise c.fail(f"output quantization must be scale 1/256, zero point {qmin}; got {s_out}, {zp_out}")
    m_beta, l_beta, diff_min = softmax.softmax_params(float(np.float32(c.opt("beta", 1.0))), float(s_in))
    if l_beta < 0:
        raise c.fail("beta * input scale is too small for the fixed-point softmax")

    kw = dict(m_beta=m_beta, l_beta=l_beta, diff_min=diff_min, out_dtype=out.dtype)
    if c.tables and x.shape and x.shape[-1] == 2:
        # Two classes: a row's outputs depend only on x0 - x1, so all 511 rows are evaluated once.
        return lut.pair_difference(softmax.softmax(lut.pair_rows(x.dtype), **kw))

    def run(inputs: list[np.ndarray | None]) -> list[np.ndarray]:
        return [softmax.softmax(inputs[0], **kw)]

    return run
