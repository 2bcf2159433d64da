"""PRELU, LEAKY_RELU, RELU, RELU6, RELU_N1_TO_1, LOGISTIC: exact kernels, as lookup tables if they allow."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from payload.model import lut
from payload.model.graph import Kernel, Tensor
from payload.model.kernels import activations
from payload.model.kernels.quant import QRANGE, f32, quantize_f32, quantize_multiplier
from payload.model.ops.context import Ctx


def unary(c: Ctx, x: Tensor, fn: Callable[[np.ndarray], np.ndarray]) -> Kernel:
    """`fn` (an exact function of each 8-bit value) as a 256-entry table, or direct with tables off."""
    if c.tables:
        return lut.per_channel(fn(lut.codes(x.dtype)), tuple(x.shape))

    def run(inputs: list[np.ndarray | None]) -> list[np.ndarray]:
        return [fn(inputs[0])]

    return run


def prepare_prelu(c: Ctx) -> Kernel:
    """PRELU; a per-channel table when alpha is a constant varying along channels only."""
    x, a, out = c.input(0), c.input(1), c.output()
    c.eight_bit(x)
    c.same_shape(x, out)
    if a.dtype != x.dtype:
        raise c.fail("alpha and input must have the same type")
    s_in, zp_in = c.qparams(x)
    s_a, zp_a = c.qparams(a)
    s_out, zp_out = c.qparams(out)
    np.broadcast_shapes(tuple(a.shape), tuple(x.shape))
    m1 = quantize_multiplier(f32(np.float32(s_in) / np.float32(s_out)))
    m2 = quantize_multiplier(f32((np.float32(s_in) * np.float32(s_a)) / np.float32(s_out)))
    const_alpha = None if a.data is None else a.data.astype(np.int64) - zp_a
    if c.tables and const_alpha is not None and all(d == 1 for d in const_alpha.shape[:-1]):
        # alpha varies along channels only: the op is a per-channel function of one byte -> exact LUT
        ch = const_alpha.shape[-1] if const_alpha.ndim else 1
        codes = lut.codes(x.dtype)[None, :]
        tables = activations.prelu(
            np.broadcast_to(codes, (ch, 256)).T.copy(),
            const_alpha.reshape(1, ch),
            zp_in=zp_in,
            zp_out=zp_out,
            pos=m1,
            neg=m2,
        ).T.copy()
        if ch > 1 and (not x.shape or x.shape[-1] != ch):
            raise c.fail(f"alpha shape {list(a.shape)} does not match input {list(x.shape)}")
        return lut.per_channel(tables, tuple(x.shape))

    def run(inputs: list[np.ndarray | None]) -> list[np.ndarray]:
        alpha = const_alpha if const_alpha is not None else inputs[1].astype(np.int64) - zp_a
        return [activations.prelu(inputs[0], alpha, zp_in=zp_in, zp_out=zp_out, pos=m1, neg=m2)]

    return run


def prepare_leaky_relu(c: Ctx) -> Kernel:
    """LEAKY_RELU as a table."""
    x, out = c.input(0), c.output()
    c.eight_bit(x)
    c.same_shape(x, out)
    s_in, zp_in = c.qparams(x)
    s_out, zp_out = c.qparams(out)
    alpha = np.float32(c.opt("alpha", 0.0))
    m_alpha = quantize_multiplier(f32((np.float32(s_in) * alpha) / np.float32(s_out)))
    m_id = quantize_multiplier(f32(np.float32(s_in) / np.float32(s_out)))
    return unary(
        c, x, lambda v: activations.leaky_relu(v, zp_in=zp_in, zp_out=zp_out, identity=m_id, alpha=m_alpha)
    )


_RELU_BOUNDS = {"RELU": (0.0, None), "RELU6": (0.0, 6.0), "RELU_N1_TO_1": (-1.0, 1.0)}


def prepare_relu(c: Ctx) -> Kernel:
    """RELU, RELU6, RELU_N1_TO_1 as a table."""
    x, out = c.input(0), c.output()
    dtype = c.eight_bit(x)
    c.same_shape(x, out)
    s_in, zp_in = c.qparams(x)
    s_out, zp_out = c.qparams(out)
    m = quantize_multiplier(f32(np.float32(s_in) / np.float32(s_out)))
    qmin, qmax = QRANGE[dtype]
    a_min, a_max = _RELU_BOUNDS[c.op.opcode]
    lo = max(qmin, quantize_f32(a_min, s_out, zp_out))
    hi = qmax if a_max is None else min(qmax, quantize_f32(a_max, s_out, zp_out))
    return unary(
        c, x, lambda v: activations.relu_x(v, zp_in=zp_in, zp_out=zp_out, multiplier=m, lo=lo, hi=hi)
    )


def prepare_logistic(c: Ctx) -> Kernel:
    """LOGISTIC (the reference kernel's own 256-entry table)."""
    x, out = c.input(0), c.output()
    dtype = c.eight_bit(x)
    c.same_shape(x, out)
    s_in, zp_in = c.qparams(x)
    s_out, zp_out = c.qparams(out)
    if s_out != np.float32(1.0 / 256):
        raise c.fail(f"output scale must be 1/256, got {s_out}")
    table = activations.logistic_table(dtype, s_in, zp_in, s_out, zp_out)  # the reference kernel is a LUT
    return unary(c, x, lambda v: activations.lookup(v, table))
