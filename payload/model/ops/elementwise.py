"""CONCATENATION, ADD, MUL, QUANTIZE, DEQUANTIZE."""

from __future__ import annotations

import numpy as np

from payload.model.graph import Kernel
from payload.model.kernels import elementwise
from payload.model.kernels.quant import f32, quantize_multiplier
from payload.model.ops.activations import unary
from payload.model.ops.context import Ctx


def prepare_concatenation(c: Ctx) -> Kernel:
    """CONCATENATION (requantizing inputs with another scale, uint8)."""
    out = c.output()
    dtype = c.eight_bit(out)
    if c.opt("fused_activation_function", "NONE") != "NONE":
        raise c.fail("a fused activation on CONCATENATION is not supported")
    rank = len(out.shape)
    axis = int(c.opt("axis", 0))
    axis = axis + rank if axis < 0 else axis
    if not 0 <= axis < rank:
        raise c.fail(f"axis {c.opt('axis')} is out of range for rank {rank}")
    s_out, zp_out = c.qparams(out)
    steps = []
    for pos in range(len(c.op.inputs)):
        t = c.input(pos)
        if t.dtype != dtype:
            raise c.fail(f"input {t.name!r} is {t.dtype.name}, output is {dtype.name}")
        s, zp = c.qparams(t)
        if (s, zp) == (s_out, zp_out):
            steps.append(None)
        elif dtype == np.int8:
            raise c.fail(f"int8 input {t.name!r} must share the output's scale and zero point")
        else:
            k = np.float32(np.float32(s) * (np.float32(1.0) / np.float32(s_out)))
            steps.append((k, np.float32(np.float32(-zp) * k)))
    for p in range(len(steps)):
        shp = list(c.input(p).shape)
        if len(shp) != rank or any(
            a != b for k, (a, b) in enumerate(zip(shp, out.shape, strict=True)) if k != axis
        ):
            raise c.fail(f"input {c.input(p).name!r} shape {shp} does not fit output {list(out.shape)}")
    if sum(c.input(p).shape[axis] for p in range(len(steps))) != out.shape[axis]:
        raise c.fail("input sizes along the axis do not add up to the output")

    def run(inputs: list[np.ndarray | None]) -> list[np.ndarray]:
        parts = [
            a if st is None else elementwise.requantize_f32(a, st[0], st[1], zp_out, dtype)
            for a, st in zip(inputs, steps, strict=True)
        ]
        return [elementwise.concatenation(parts, axis)]

    return run


def _binary(c: Ctx):
    x1, x2, out = c.input(0), c.input(1), c.output()
    for t in (x1, x2, out):
        c.eight_bit(t)
    if not x1.dtype == x2.dtype == out.dtype:
        raise c.fail("inputs and output must have the same type")
    if np.broadcast_shapes(tuple(x1.shape), tuple(x2.shape)) != tuple(out.shape):
        raise c.fail(f"shapes {list(x1.shape)} and {list(x2.shape)} do not broadcast to {list(out.shape)}")
    return x1, x2, out


def prepare_add(c: Ctx) -> Kernel:
    """ADD."""
    x1, x2, out = _binary(c)
    s1, zp1 = c.qparams(x1)
    s2, zp2 = c.qparams(x2)
    s_out, zp_out = c.qparams(out)
    twice_max = 2.0 * float(max(np.float32(s1), np.float32(s2)))
    m1 = quantize_multiplier(float(s1) / twice_max)
    m2 = quantize_multiplier(float(s2) / twice_max)
    mo = quantize_multiplier(twice_max / ((1 << elementwise.ADD_LEFT_SHIFT) * float(s_out)))
    lo, hi = c.activation(out)
    kw = dict(zp1=zp1, zp2=zp2, m1=m1, m2=m2, mo=mo, zp_out=zp_out, lo=lo, hi=hi, dtype=out.dtype)

    def run(inputs: list[np.ndarray | None]) -> list[np.ndarray]:
        return [elementwise.add(inputs[0], inputs[1], **kw)]

    return run


def prepare_mul(c: Ctx) -> Kernel:
    """MUL."""
    x1, x2, out = _binary(c)
    s1, zp1 = c.qparams(x1)
    s2, zp2 = c.qparams(x2)
    s_out, zp_out = c.qparams(out)
    m = quantize_multiplier(f32((np.float32(s1) * np.float32(s2)) / np.float32(s_out)))
    lo, hi = c.activation(out)

    def run(inputs: list[np.ndarray | None]) -> list[np.ndarray]:
        return [
            elementwise.mul(
                inputs[0], inputs[1], zp1=zp1, zp2=zp2, m=m, zp_out=zp_out, lo=lo, hi=hi, dtype=out.dtype
            )
        ]

    return run


def prepare_quantize(c: Ctx) -> Kernel:
    """QUANTIZE from float32, or 8-bit to 8-bit as a table (a sign-bit flip where exact)."""
    x, out = c.input(0), c.output()
    dtype = c.eight_bit(out)
    if tuple(x.shape) != tuple(out.shape):
        raise c.fail(f"output shape {list(out.shape)} != input shape {list(x.shape)}")
    s_out, zp_out = c.qparams(out)
    if x.dtype == np.float32:

        def run_float(inputs: list[np.ndarray | None]) -> list[np.ndarray]:
            return [elementwise.quantize_float(inputs[0], s_out, zp_out, dtype)]

        return run_float
    c.eight_bit(x)
    s_in, zp_in = c.qparams(x)
    m = quantize_multiplier(float(s_in) / float(s_out))
    if m == (1 << 30, 1) and x.dtype != dtype and zp_in - zp_out == (128 if x.dtype == np.uint8 else -128):

        def run_flip(inputs: list[np.ndarray | None]) -> list[np.ndarray]:
            return [elementwise.flip_sign_bit(inputs[0], dtype)]

        return run_flip

    return unary(c, x, lambda v: elementwise.requantize(v, zp_in=zp_in, zp_out=zp_out, m=m, dtype=dtype))


def prepare_dequantize(c: Ctx) -> Kernel:
    """DEQUANTIZE to float32."""
    x, out = c.input(0), c.output()
    c.eight_bit(x)
    if out.dtype != np.float32:
        raise c.fail(f"output is {out.dtype.name}, expected float32")
    if tuple(x.shape) != tuple(out.shape):
        raise c.fail(f"output shape {list(out.shape)} != input shape {list(x.shape)}")
    s, zp = c.qparams(x)

    def run(inputs: list[np.ndarray | None]) -> list[np.ndarray]:
        return [elementwise.dequantize(inputs[0], s, zp)]

    return run
