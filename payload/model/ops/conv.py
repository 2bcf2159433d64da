"""CONV_2D, DEPTHWISE_CONV_2D, TRANSPOSE_CONV, FULLY_CONNECTED: weights, requant and geometry at load."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

from payload.model.graph import Kernel, Tensor
from payload.model.kernels import conv
from payload.model.kernels.quant import QRANGE, quantize_multipliers
from payload.model.ops.context import Ctx


def _weight_quant(c: Ctx, w: Tensor, channels: int) -> tuple[np.ndarray, int]:
    """Per-channel weight scales broadcast to `channels`, and the (per-tensor) weight zero point."""
    if w.quant is None:
        raise c.fail(f"weights {w.name!r} are not quantized")
    scales = w.quant.scale.astype(np.float32)
    zps = w.quant.zero_point
    if scales.size not in (1, channels):
        raise c.fail(f"weights {w.name!r} have {scales.size} scales for {channels} output channels")
    if np.any(zps != zps[0]):
        raise c.fail(
            f"weights {w.name!r} have per-channel zero points; only symmetric per-channel is supported"
        )
    if scales.size > 1 and zps[0] != 0:
        raise c.fail(f"per-channel weights {w.name!r} must have zero point 0")
    return np.broadcast_to(scales, (channels,)).copy(), int(zps[0])


def _conv_requant(c: Ctx, x: Tensor, w_scales: np.ndarray, out: Tensor, per_channel_double: bool):
    """Requant for conv-like ops: per-channel double multipliers (int8) or one mixed-precision (uint8)."""
    s_in, _ = c.qparams(x)
    s_out, zp_out = c.qparams(out)
    if per_channel_double:
        reals = [(float(s_in) * float(sw)) / float(s_out) for sw in w_scales]
    else:
        if np.any(w_scales != w_scales[0]):
            raise c.fail("uint8 convolutions need per-tensor weights")
        reals = [float(np.float32(s_in) * np.float32(w_scales[0])) / float(s_out)] * len(w_scales)
    multiplier, shift = quantize_multipliers(np.array(reals, dtype=np.float64))
    lo, hi = c.activation(out)
    return conv.Requant(
        multiplier=multiplier,
        shift=shift,
        zero_point=zp_out,
        lo=lo,
        hi=hi,
        dtype=out.dtype,
    )


def _bias(c: Ctx, pos: int, channels: int) -> np.ndarray:
    t = c.input(pos, required=False)
    if t is None:
        return np.zeros(channels, dtype=np.int64)
    if t.data is None:
        raise c.fail(f"bias {t.name!r} must be a constant")
    b = t.data.astype(np.int64).ravel()
    if b.size != channels:
        raise c.fail(f"bias {t.name!r} has {b.size} values for {channels} output channels")
    return b


def geometry(c: Ctx, in_hw, k_hw, out: Tensor, *, dilation=True):
    """Strides, dilations, output size and leading padding of a windowed op, checked."""
    padding = c.opt("padding", "SAME")
    if padding not in ("SAME", "VALID"):
        raise c.fail(f"padding {padding} is not supported")
    sh, sw = int(c.opt("stride_h", 1)), int(c.opt("stride_w", 1))
    dh, dw = (int(c.opt("dilation_h_factor", 1)), int(c.opt("dilation_w_factor", 1))) if dilation else (1, 1)
    if min(sh, sw, dh, dw) < 1:
        raise c.fail(f"strides ({sh}, {sw}) and dilations ({dh}, {dw}) must be >= 1")
    if out.shape[0] != c.input(0).shape[0]:
        raise c.fail(f"output batch {out.shape[0]} != input batch {c.input(0).shape[0]}")
    for size, k, d in ((in_hw[0], k_hw[0], dh), (in_hw[1], k_hw[1], dw)):
        if (k - 1) * d + 1 > 2 * size + 1:  # taps that can only ever land in padding
            raise c.fail(f"kernel {k} with dilation {d} spans more than twice the input size {size}")
    oh = conv.out_size(in_hw[0], k_hw[0], sh, dh, padding)
    ow = conv.out_size(in_hw[1], k_hw[1], sw, dw, padding)
    if oh < 1 or ow < 1 or tuple(out.shape[1:3]) != (oh, ow):
        raise c.fail(f"output shape {list(out.shape)} does not match the computed {oh}x{ow}")
    pad = (conv.pad_before(in_hw[0], k_hw[0], sh, dh, oh), conv.pad_before(in_hw[1], k_hw[1], sw, dw, ow))
    return (sh, sw), (dh, dw), (oh, ow), pad


def _conv_inputs(c: Ctx, rank_w: int = 4):
    x, w, out = c.input(0), c.input(1), c.output()
    c.eight_bit(x)
    c.eight_bit(out)
    wd = c.const(1, "weights")
    if wd.ndim != rank_w or len(x.shape) != 4:
        raise c.fail(f"expected 4-D input and weights, got {list(x.shape)} and {list(wd.shape)}")
    if wd.dtype not in QRANGE:
        raise c.fail(f"weights {w.name!r} are {wd.dtype.name}, expected 8-bit")
    return x, w, wd, out


class Window(NamedTuple):
    """CONV_2D / DEPTHWISE_CONV_2D geometry and requant fixed at load: the kernels' shared keywords."""

    kernel: tuple[int, int]
    stride: tuple[int, int]
    dilation: tuple[int, int]
    out_hw: tuple[int, int]
    pad: tuple[int, int]
    zp_in: int
    requant: conv.Requant


def _window(
    c: Ctx, x: Tensor, w: Tensor, out: Tensor, kernel: tuple[int, int], channels: int
) -> tuple[Window, int]:
    """The `Window` of a windowed conv with `channels` outputs, and its weights' zero point."""
    stride, dil, out_hw, pad = geometry(c, x.shape[1:3], kernel, out)
    w_scales, zp_w = _weight_quant(c, w, channels)
    requant = _conv_requant(c, x, w_scales, out, per_channel_double=x.dtype == np.int8)
    _, zp_in = c.qparams(x)
    return Window(kernel, stride, dil, out_hw, pad, zp_in, requant), zp_w


def _on_input(pos: int, fn: Callable[..., np.ndarray], *args: Any, **kwargs: Any) -> Kernel:
    """The op's kernel: `fn(inputs[pos], *args, **kwargs)`, everything but the input fixed at load."""

    def run(inputs: list[np.ndarray | None]) -> list[np.ndarray]:
        return [fn(inputs[pos], *args, **kwargs)]

    return run


def prepare_conv2d(c: Ctx) -> Kernel:
    """CONV_2D."""
    x, w, wd, out = _conv_inputs(c)
    o, kh, kw, ci = wd.shape
    if ci != x.shape[3]:
        raise c.fail(f"grouped convolution (filter depth {ci}, input depth {x.shape[3]}) is not supported")
    if out.shape[3] != o:
        raise c.fail(f"output depth {out.shape[3]} != filter count {o}")
    win, zp_w = _window(c, x, w, out, (kh, kw), o)
    center = conv.center_of(x.dtype)
    wq = wd.astype(np.int64) - zp_w
    w_sum = wq.reshape(o, -1).sum(axis=1)
    acc_dtype = conv.accumulator_dtype(128, np.abs(wq).reshape(o, -1).sum(axis=1))
    strip = conv.strip_width(o, kw, win.out_hw[1])
    w_cols = conv.banded_weights(wq, strip, win.stride[1], win.dilation[1], acc_dtype)
    bias = _bias(c, 2, o) + (center - win.zp_in) * w_sum
    return _on_input(0, conv.conv2d, w_cols, bias, center=center, strip=strip, **win._asdict())


def prepare_depthwise(c: Ctx) -> Kernel:
    """DEPTHWISE_CONV_2D."""
    x, w, wd, out = _conv_inputs(c)
    _, kh, kw, oc = wd.shape
    ci = x.shape[3]
    mult = int(c.opt("depth_multiplier", 0)) or (oc // ci if ci else 0)
    if ci * mult != oc or out.shape[3] != oc:
        raise c.fail(f"filter depth {oc} != input depth {ci} x depth multiplier {mult}")
    win, zp_w = _window(c, x, w, out, (kh, kw), oc)
    w_taps = (wd[0].astype(np.int64) - zp_w).astype(np.int32)
    bias = _bias(c, 2, oc)
    return _on_input(0, conv.depthwise_conv2d, w_taps, bias, depth_multiplier=mult, **win._asdict())


def prepare_transpose_conv(c: Ctx) -> Kernel:
    """TRANSPOSE_CONV."""
    shape_arr = c.const(0, "output_shape")
    x, w, out = c.input(2), c.input(1), c.output()
    c.eight_bit(x)
    c.eight_bit(out)
    wd = c.const(1, "weights")
    if wd.ndim != 4 or len(x.shape) != 4 or wd.dtype not in QRANGE:
        raise c.fail("expected 4-D 8-bit weights and a 4-D input")
    o, kh, kw, ci = wd.shape
    if ci != x.shape[3]:
        raise c.fail(f"filter depth {ci} != input depth {x.shape[3]}")
    out_shape = tuple(int(v) for v in np.asarray(shape_arr).ravel())
    if out_shape != tuple(out.shape) or out_shape[3] != o or out_shape[0] != x.shape[0]:
        raise c.fail(f"output_shape {list(out_shape)} does not match output tensor {list(out.shape)}")
    padding = c.opt("padding", "SAME")
    sh, sw = int(c.opt("stride_h", 1)), int(c.opt("stride_w", 1))
    if padding not in ("SAME", "VALID") or min(sh, sw) < 1:
        raise c.fail(f"padding {padding} with strides ({sh}, {sw}) is not supported")
    oh, ow = out_shape[1:3]
    if (conv.out_size(oh, kh, sh, 1, padding), conv.out_size(ow, kw, sw, 1, padding)) != tuple(x.shape[1:3]):
        raise c.fail(f"input {list(x.shape)} is inconsistent with output_shape {list(out_shape)}")
    if sh > oh or sw > ow or kh * kw * ci * sh * sw * o > 2**26:
        raise c.fail(f"strides ({sh}, {sw}) with a {kh}x{kw} kernel are too large for output {oh}x{ow}")
    pad = (conv.pad_before(oh, kh, sh, 1, x.shape[1]), conv.pad_before(ow, kw, sw, 1, x.shape[2]))
    w_scales, zp_w = _weight_quant(c, w, o)
    requant = _conv_requant(c, x, w_scales, out, per_channel_double=x.dtype == np.int8)
    _, zp_in = c.qparams(x)
    wq = wd.astype(np.int64) - zp_w
    acc_dtype = conv.accumulator_dtype(255, np.abs(wq).reshape(o, -1).sum(axis=1))
    w_mat = conv.phase_weights(wq, (sh, sw), acc_dtype)
    bias = _bias(c, 3, o)

    return _on_input(
        2,
        conv.transpose_conv,
        w_mat,
        bias,
        kernel=(kh, kw),
        stride=(sh, sw),
        out_hw=(oh, ow),
        pad=pad,
        zp_in=zp_in,
        requant=requant,
    )


def prepare_fully_connected(c: Ctx) -> Kernel:
    """FULLY_CONNECTED (double-precision requantization, as LiteRT's reference)."""
    x, w, out = c.input(0), c.input(1), c.output()
    c.eight_bit(x)
    c.eight_bit(out)
    wd = c.const(1, "weights")
    if wd.ndim != 2 or wd.dtype not in QRANGE:
        raise c.fail(f"weights must be 2-D 8-bit, got {list(wd.shape)} {wd.dtype.name}")
    if c.opt("weights_format", "DEFAULT") != "DEFAULT":
        raise c.fail(f"weights_format {c.opt('weights_format')} is not supported")
    o, i = wd.shape
    n_in = int(np.prod(x.shape))
    if i == 0 or n_in % i or int(np.prod(out.shape)) != (n_in // i) * o:
        raise c.fail(f"input {list(x.shape)} and output {list(out.shape)} do not fit weights {[o, i]}")
    w_scales, zp_w = _weight_quant(c, w, o)
    s_in, zp_in = c.qparams(x)
    s_out, zp_out = c.qparams(out)
    lo, hi = c.activation(out)
    # LiteRT 2.3.0's reference FC requantizes in double for every 8-bit variant, per-tensor included
    # (reference/fully_connected.h: round(double(acc) * (double(s_in) * double(s_w) / double(s_out)));
    # the spec's "per-tensor: integer MBQM" [S] claim gives +-1 mismatches against BUILTIN_REF).
    mults = np.array([(float(s_in) * float(sw)) / float(s_out) for sw in w_scales])
    requant = conv.DoubleRequant(mults, zp_out, lo, hi, out.dtype)
    center = conv.center_of(x.dtype)
    wq = wd.astype(np.int64) - zp_w
    acc_dtype = conv.accumulator_dtype(128, np.abs(wq).sum(axis=1))
    w_cols = np.ascontiguousarray(wq.T.astype(acc_dtype))
    bias = _bias(c, 2, o) + (center - zp_in) * wq.sum(axis=1)
    out_shape = tuple(out.shape)

    return _on_input(
        0, conv.fully_connected, w_cols, bias, center=center, out_shape=out_shape, requant=requant
    )
