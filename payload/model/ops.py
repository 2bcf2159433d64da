"""Per-op preparation: everything that depends only on the model is computed once, at load.

Unary ops on one 8-bit input (PRELU with per-channel alpha, LEAKY_RELU, RELU*, LOGISTIC, 8-bit QUANTIZE)
are evaluated once at load on all 256 codes with the exact kernel and then applied as a lookup table:
exact by construction, and one gather per frame instead of a dozen int64 passes.

`prepare(op, graph)` returns a callable taking the op's input arrays (constants included, None for an
absent optional input) and returning its output arrays. The executor calls it per frame.

Options keys (from `payload.model.reader`, snake_case, enums as names) used per op:
- CONV_2D: padding ("SAME"/"VALID"), stride_w, stride_h, dilation_w_factor, dilation_h_factor,
  fused_activation_function ("NONE"/"RELU"/"RELU6"/"RELU_N1_TO_1").
- DEPTHWISE_CONV_2D: the CONV_2D keys plus depth_multiplier.
- TRANSPOSE_CONV: padding, stride_w, stride_h, fused_activation_function (v4; absent in v3 = NONE).
- FULLY_CONNECTED: fused_activation_function, weights_format ("DEFAULT" only), keep_num_dims.
- MAX_POOL_2D / AVERAGE_POOL_2D: padding, stride_w, stride_h, filter_width, filter_height,
  fused_activation_function.
- CONCATENATION: axis, fused_activation_function (must be NONE).
- ADD / MUL: fused_activation_function.
- SOFTMAX: beta.  LEAKY_RELU: alpha.
- RESIZE_BILINEAR: align_corners, half_pixel_centers.  RESIZE_NEAREST_NEIGHBOR: align_corners,
  half_pixel_centers.
- PRELU, RELU, RELU6, RELU_N1_TO_1, LOGISTIC, QUANTIZE, DEQUANTIZE, RESHAPE, PAD: none used.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from payload.errors import ModelError
from payload.model.graph import Graph, Operator, Tensor
from payload.model.kernels import activations, conv, elementwise, pool, resize, shape, softmax
from payload.model.kernels.quant import QRANGE, activation_range, f32, quantize_f32, quantize_multiplier

Kernel = Callable[[list[np.ndarray | None]], list[np.ndarray]]

SUPPORTED: dict[str, tuple[int, ...]] = {
    "CONV_2D": (1, 2, 3),
    "DEPTHWISE_CONV_2D": (1, 2, 3, 4, 5, 6),
    "TRANSPOSE_CONV": (1, 2, 3, 4),
    "FULLY_CONNECTED": (1, 2, 3, 4, 5, 6, 7, 8, 9),
    "PRELU": (1,),
    "LEAKY_RELU": (1, 2),
    "RELU": (1, 2, 3),
    "RELU6": (1, 2, 3),
    "RELU_N1_TO_1": (1,),
    "LOGISTIC": (1, 2, 3),
    "MAX_POOL_2D": (1, 2, 3),
    "AVERAGE_POOL_2D": (1, 2, 3),
    "CONCATENATION": (1, 2, 3),
    "ADD": (1, 2, 3, 4, 5),
    "MUL": (1, 2, 3, 4, 5, 6),
    "SOFTMAX": (1, 2, 3),
    "QUANTIZE": (1, 2, 3),
    "DEQUANTIZE": (1, 2, 3, 4, 5, 6),
    "RESHAPE": (1, 2, 3),
    "PAD": (1, 2, 3, 4),
    "RESIZE_BILINEAR": (1, 2, 3, 4),
    "RESIZE_NEAREST_NEIGHBOR": (1, 2, 3, 4),
}


class _Ctx:
    """Accessors for one op's tensors that raise ModelError naming the op."""

    def __init__(self, op: Operator, graph: Graph) -> None:
        self.op = op
        self.graph = graph
        self.where = f"op {op.index} {op.opcode}"

    def fail(self, reason: str) -> ModelError:
        return ModelError(f"{self.where}: {reason}")

    def input(self, pos: int, *, required: bool = True) -> Tensor | None:
        if pos >= len(self.op.inputs) or self.op.inputs[pos] == -1:
            if required:
                raise self.fail(f"missing input {pos}")
            return None
        return self.graph.tensors[self.op.inputs[pos]]

    def output(self, pos: int = 0) -> Tensor:
        if pos >= len(self.op.outputs):
            raise self.fail(f"missing output {pos}")
        return self.graph.tensors[self.op.outputs[pos]]

    def const(self, pos: int, what: str) -> np.ndarray:
        t = self.input(pos)
        if t.data is None:
            raise self.fail(f"{what} (tensor {t.name!r}) must be a constant")
        return t.data

    def qparams(self, t: Tensor) -> tuple[float, int]:
        if t.quant is None:
            raise self.fail(f"tensor {t.name!r} has no quantization parameters")
        if t.quant.per_channel:
            raise self.fail(f"tensor {t.name!r} must be per-tensor quantized")
        return t.quant.scalar

    def eight_bit(self, t: Tensor) -> np.dtype:
        if t.dtype not in QRANGE:
            raise self.fail(f"tensor {t.name!r} is {t.dtype.name}, expected int8 or uint8")
        return t.dtype

    def opt(self, key: str, default=None):
        return self.op.options.get(key, default)

    def activation(self, out: Tensor) -> tuple[int, int]:
        act = self.opt("fused_activation_function", "NONE")
        s, zp = self.qparams(out)
        try:
            return activation_range(act, s, zp, out.dtype)
        except ValueError:
            raise self.fail(f"fused activation {act} is not supported") from None


def prepare(op: Operator, graph: Graph) -> Kernel:
    """Precompute everything for `op` and return its per-frame kernel call."""
    fn = _PREPARE.get(op.opcode)
    if fn is None:
        raise ModelError(f"op {op.index} {op.opcode}: operator is not supported by the numpy runtime")
    try:
        with np.errstate(all="ignore"):  # hostile scales overflow float32; caught below as bad multipliers
            return fn(_Ctx(op, graph))
    except ModelError:
        raise
    except (ValueError, TypeError, IndexError, KeyError, ZeroDivisionError, OverflowError) as exc:
        raise ModelError(f"op {op.index} {op.opcode}: invalid parameters ({exc})") from None


# ----------------------------------------------------------------------------------------------
# Convolutions


def _weight_quant(c: _Ctx, w: Tensor, channels: int) -> tuple[np.ndarray, int]:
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


def _conv_requant(c: _Ctx, x: Tensor, w_scales: np.ndarray, out: Tensor, per_channel_double: bool):
    """Requant for conv-like ops: per-channel double multipliers (int8) or one mixed-precision (uint8)."""
    s_in, _ = c.qparams(x)
    s_out, zp_out = c.qparams(out)
    if per_channel_double:
        reals = [(float(s_in) * float(sw)) / float(s_out) for sw in w_scales]
    else:
        if np.any(w_scales != w_scales[0]):
            raise c.fail("uint8 convolutions need per-tensor weights")
        reals = [float(np.float32(s_in) * np.float32(w_scales[0])) / float(s_out)] * len(w_scales)
    pairs = [quantize_multiplier(r) for r in reals]
    lo, hi = c.activation(out)
    return conv.Requant(
        multiplier=np.array([p[0] for p in pairs], dtype=np.int64),
        shift=np.array([p[1] for p in pairs], dtype=np.int64),
        zero_point=zp_out,
        lo=lo,
        hi=hi,
        dtype=out.dtype,
    )


def _bias(c: _Ctx, pos: int, channels: int) -> np.ndarray:
    t = c.input(pos, required=False)
    if t is None:
        return np.zeros(channels, dtype=np.int64)
    if t.data is None:
        raise c.fail(f"bias {t.name!r} must be a constant")
    b = t.data.astype(np.int64).ravel()
    if b.size != channels:
        raise c.fail(f"bias {t.name!r} has {b.size} values for {channels} output channels")
    return b


def _geometry(c: _Ctx, in_hw, k_hw, out: Tensor, *, dilation=True):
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


def _conv_inputs(c: _Ctx, rank_w: int = 4):
    x, w, out = c.input(0), c.input(1), c.output()
    c.eight_bit(x)
    c.eight_bit(out)
    wd = c.const(1, "weights")
    if wd.ndim != rank_w or len(x.shape) != 4:
        raise c.fail(f"expected 4-D input and weights, got {list(x.shape)} and {list(wd.shape)}")
    if wd.dtype not in QRANGE:
        raise c.fail(f"weights {w.name!r} are {wd.dtype.name}, expected 8-bit")
    return x, w, wd, out


def _prepare_conv2d(c: _Ctx) -> Kernel:
    x, w, wd, out = _conv_inputs(c)
    o, kh, kw, ci = wd.shape
    if ci != x.shape[3]:
        raise c.fail(f"grouped convolution (filter depth {ci}, input depth {x.shape[3]}) is not supported")
    if out.shape[3] != o:
        raise c.fail(f"output depth {out.shape[3]} != filter count {o}")
    stride, dil, out_hw, pad = _geometry(c, x.shape[1:3], (kh, kw), out)
    w_scales, zp_w = _weight_quant(c, w, o)
    requant = _conv_requant(c, x, w_scales, out, per_channel_double=x.dtype == np.int8)
    _, zp_in = c.qparams(x)
    center = conv.center_of(x.dtype)
    wq = wd.astype(np.int64) - zp_w
    w_sum = wq.reshape(o, -1).sum(axis=1)
    acc_dtype = conv.accumulator_dtype(128, np.abs(wq).reshape(o, -1).sum(axis=1))
    strip = conv.strip_width(o, kw, out_hw[1])
    w_cols = conv.banded_weights(wq, strip, stride[1], dil[1], acc_dtype)
    bias = _bias(c, 2, o) + (center - zp_in) * w_sum

    def run(inputs: list[np.ndarray | None]) -> list[np.ndarray]:
        return [
            conv.conv2d(
                inputs[0],
                w_cols,
                bias,
                kernel=(kh, kw),
                stride=stride,
                dilation=dil,
                out_hw=out_hw,
                pad=pad,
                zp_in=zp_in,
                center=center,
                requant=requant,
                strip=strip,
            )
        ]

    return run


def _prepare_depthwise(c: _Ctx) -> Kernel:
    x, w, wd, out = _conv_inputs(c)
    _, kh, kw, oc = wd.shape
    ci = x.shape[3]
    mult = int(c.opt("depth_multiplier", 0)) or (oc // ci if ci else 0)
    if ci * mult != oc or out.shape[3] != oc:
        raise c.fail(f"filter depth {oc} != input depth {ci} x depth multiplier {mult}")
    stride, dil, out_hw, pad = _geometry(c, x.shape[1:3], (kh, kw), out)
    w_scales, zp_w = _weight_quant(c, w, oc)
    requant = _conv_requant(c, x, w_scales, out, per_channel_double=x.dtype == np.int8)
    _, zp_in = c.qparams(x)
    w_taps = (wd[0].astype(np.int64) - zp_w).astype(np.int32)
    bias = _bias(c, 2, oc)

    def run(inputs: list[np.ndarray | None]) -> list[np.ndarray]:
        return [
            conv.depthwise_conv2d(
                inputs[0],
                w_taps,
                bias,
                kernel=(kh, kw),
                stride=stride,
                dilation=dil,
                out_hw=out_hw,
                pad=pad,
                zp_in=zp_in,
                depth_multiplier=mult,
                requant=requant,
            )
        ]

    return run


def _prepare_transpose_conv(c: _Ctx) -> Kernel:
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

    def run(inputs: list[np.ndarray | None]) -> list[np.ndarray]:
        return [
            conv.transpose_conv(
                inputs[2],
                w_mat,
                bias,
                kernel=(kh, kw),
                stride=(sh, sw),
                out_hw=(oh, ow),
                pad=pad,
                zp_in=zp_in,
                requant=requant,
            )
        ]

    return run


def _prepare_fully_connected(c: _Ctx) -> Kernel:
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

    def run(inputs: list[np.ndarray | None]) -> list[np.ndarray]:
        return [
            conv.fully_connected(inputs[0], w_cols, bias, center=center, out_shape=out_shape, requant=requant)
        ]

    return run


# ----------------------------------------------------------------------------------------------
# Activations


def _same_shape(c: _Ctx, a: Tensor, b: Tensor) -> None:
    if tuple(a.shape) != tuple(b.shape):
        raise c.fail(f"output shape {list(b.shape)} != input shape {list(a.shape)}")
    if a.dtype != b.dtype:
        raise c.fail(f"output type {b.dtype.name} != input type {a.dtype.name}")


def _prepare_prelu(c: _Ctx) -> Kernel:
    x, a, out = c.input(0), c.input(1), c.output()
    c.eight_bit(x)
    _same_shape(c, x, out)
    if a.dtype != x.dtype:
        raise c.fail("alpha and input must have the same type")
    s_in, zp_in = c.qparams(x)
    s_a, zp_a = c.qparams(a)
    s_out, zp_out = c.qparams(out)
    np.broadcast_shapes(tuple(a.shape), tuple(x.shape))
    m1 = quantize_multiplier(f32(np.float32(s_in) / np.float32(s_out)))
    m2 = quantize_multiplier(f32((np.float32(s_in) * np.float32(s_a)) / np.float32(s_out)))
    const_alpha = None if a.data is None else a.data.astype(np.int64) - zp_a
    if const_alpha is not None and all(d == 1 for d in const_alpha.shape[:-1]):
        # alpha varies along channels only: the op is a per-channel function of one byte -> exact LUT
        ch = const_alpha.shape[-1] if const_alpha.ndim else 1
        codes = activations.all_codes(x.dtype)[None, :]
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

        def run_lut(inputs: list[np.ndarray | None]) -> list[np.ndarray]:
            return [activations.lookup_per_channel(inputs[0], tables)]

        return run_lut

    def run(inputs: list[np.ndarray | None]) -> list[np.ndarray]:
        alpha = const_alpha if const_alpha is not None else inputs[1].astype(np.int64) - zp_a
        return [activations.prelu(inputs[0], alpha, zp_in=zp_in, zp_out=zp_out, pos=m1, neg=m2)]

    return run


def _prepare_leaky_relu(c: _Ctx) -> Kernel:
    x, out = c.input(0), c.output()
    c.eight_bit(x)
    _same_shape(c, x, out)
    s_in, zp_in = c.qparams(x)
    s_out, zp_out = c.qparams(out)
    alpha = np.float32(c.opt("alpha", 0.0))
    m_alpha = quantize_multiplier(f32((np.float32(s_in) * alpha) / np.float32(s_out)))
    m_id = quantize_multiplier(f32(np.float32(s_in) / np.float32(s_out)))
    table = activations.leaky_relu(
        activations.all_codes(x.dtype), zp_in=zp_in, zp_out=zp_out, identity=m_id, alpha=m_alpha
    )

    def run(inputs: list[np.ndarray | None]) -> list[np.ndarray]:
        return [activations.lookup(inputs[0], table)]

    return run


_RELU_BOUNDS = {"RELU": (0.0, None), "RELU6": (0.0, 6.0), "RELU_N1_TO_1": (-1.0, 1.0)}


def _prepare_relu(c: _Ctx) -> Kernel:
    x, out = c.input(0), c.output()
    dtype = c.eight_bit(x)
    _same_shape(c, x, out)
    s_in, zp_in = c.qparams(x)
    s_out, zp_out = c.qparams(out)
    m = quantize_multiplier(f32(np.float32(s_in) / np.float32(s_out)))
    qmin, qmax = QRANGE[dtype]
    a_min, a_max = _RELU_BOUNDS[c.op.opcode]
    lo = max(qmin, quantize_f32(a_min, s_out, zp_out))
    hi = qmax if a_max is None else min(qmax, quantize_f32(a_max, s_out, zp_out))
    table = activations.relu_x(
        activations.all_codes(dtype), zp_in=zp_in, zp_out=zp_out, multiplier=m, lo=lo, hi=hi
    )

    def run(inputs: list[np.ndarray | None]) -> list[np.ndarray]:
        return [activations.lookup(inputs[0], table)]

    return run


def _prepare_logistic(c: _Ctx) -> Kernel:
    x, out = c.input(0), c.output()
    dtype = c.eight_bit(x)
    _same_shape(c, x, out)
    s_in, zp_in = c.qparams(x)
    s_out, zp_out = c.qparams(out)
    if s_out != np.float32(1.0 / 256):
        raise c.fail(f"output scale must be 1/256, got {s_out}")
    table = activations.logistic_table(dtype, s_in, zp_in, s_out, zp_out)

    def run(inputs: list[np.ndarray | None]) -> list[np.ndarray]:
        return [activations.lookup(inputs[0], table)]

    return run


# ----------------------------------------------------------------------------------------------
# Pooling


def _prepare_pool(c: _Ctx) -> Kernel:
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
    stride, _, out_hw, pad = _geometry(c, x.shape[1:3], (kh, kw), out, dilation=False)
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


# ----------------------------------------------------------------------------------------------
# Elementwise


def _prepare_concatenation(c: _Ctx) -> Kernel:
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


def _binary(c: _Ctx):
    x1, x2, out = c.input(0), c.input(1), c.output()
    for t in (x1, x2, out):
        c.eight_bit(t)
    if not x1.dtype == x2.dtype == out.dtype:
        raise c.fail("inputs and output must have the same type")
    if np.broadcast_shapes(tuple(x1.shape), tuple(x2.shape)) != tuple(out.shape):
        raise c.fail(f"shapes {list(x1.shape)} and {list(x2.shape)} do not broadcast to {list(out.shape)}")
    return x1, x2, out


def _prepare_add(c: _Ctx) -> Kernel:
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


def _prepare_mul(c: _Ctx) -> Kernel:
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


def _prepare_quantize(c: _Ctx) -> Kernel:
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

    table = elementwise.requantize(
        activations.all_codes(x.dtype), zp_in=zp_in, zp_out=zp_out, m=m, dtype=dtype
    )

    def run(inputs: list[np.ndarray | None]) -> list[np.ndarray]:
        return [activations.lookup(inputs[0], table)]

    return run


def _prepare_dequantize(c: _Ctx) -> Kernel:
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


def _prepare_softmax(c: _Ctx) -> Kernel:
    x, out = c.input(0), c.output()
    c.eight_bit(x)
    _same_shape(c, x, out)
    s_in, _ = c.qparams(x)
    s_out, zp_out = c.qparams(out)
    qmin = QRANGE[out.dtype][0]
    if abs(s_out * 256 - 1) > 1e-3 or zp_out != qmin:
        raise c.fail(f"output quantization must be scale 1/256, zero point {qmin}; got {s_out}, {zp_out}")
    m_beta, l_beta, diff_min = softmax.softmax_params(float(np.float32(c.opt("beta", 1.0))), float(s_in))
    if l_beta < 0:
        raise c.fail("beta * input scale is too small for the fixed-point softmax")

    kw = dict(m_beta=m_beta, l_beta=l_beta, diff_min=diff_min, out_dtype=out.dtype)
    if x.shape and x.shape[-1] == 2:
        # Two classes: a row's outputs depend only on x0 - x1, so all 511 rows are evaluated once.
        lo = QRANGE[x.dtype][0]
        d = np.arange(-255, 256, dtype=np.int64)
        rows = np.stack([np.maximum(d, 0), np.maximum(-d, 0)], axis=1) + lo  # same differences, in range
        table = softmax.softmax(rows.astype(x.dtype), **kw)

        def run_pair(inputs: list[np.ndarray | None]) -> list[np.ndarray]:
            v = inputs[0]
            diff = np.subtract(v[..., 0], v[..., 1], dtype=np.int16)
            diff += 255
            return [table[diff]]

        return run_pair

    def run(inputs: list[np.ndarray | None]) -> list[np.ndarray]:
        return [softmax.softmax(inputs[0], **kw)]

    return run


# ----------------------------------------------------------------------------------------------
# Shapes and resizing


def _prepare_reshape(c: _Ctx) -> Kernel:
    x, out = c.input(0), c.output()
    if int(np.prod(x.shape)) != int(np.prod(out.shape)):
        raise c.fail(f"cannot reshape {list(x.shape)} to {list(out.shape)}")
    out_shape = tuple(out.shape)

    def run(inputs: list[np.ndarray | None]) -> list[np.ndarray]:
        return [shape.reshape(inputs[0], out_shape)]

    return run


def _prepare_pad(c: _Ctx) -> Kernel:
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


def _resize_common(c: _Ctx):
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


def _prepare_resize_bilinear(c: _Ctx) -> Kernel:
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


def _prepare_resize_nearest(c: _Ctx) -> Kernel:
    x, out, ac, hp = _resize_common(c)
    (h, w), (oh, ow) = x.shape[1:3], out.shape[1:3]
    ys, xs = resize.nearest_coords(h, oh, ac, hp), resize.nearest_coords(w, ow, ac, hp)

    def run(inputs: list[np.ndarray | None]) -> list[np.ndarray]:
        return [resize.resize_nearest(inputs[0], ys, xs)]

    return run


_PREPARE: dict[str, Callable[[_Ctx], Kernel]] = {
    "CONV_2D": _prepare_conv2d,
    "DEPTHWISE_CONV_2D": _prepare_depthwise,
    "TRANSPOSE_CONV": _prepare_transpose_conv,
    "FULLY_CONNECTED": _prepare_fully_connected,
    "PRELU": _prepare_prelu,
    "LEAKY_RELU": _prepare_leaky_relu,
    "RELU": _prepare_relu,
    "RELU6": _prepare_relu,
    "RELU_N1_TO_1": _prepare_relu,
    "LOGISTIC": _prepare_logistic,
    "MAX_POOL_2D": _prepare_pool,
    "AVERAGE_POOL_2D": _prepare_pool,
    "CONCATENATION": _prepare_concatenation,
    "ADD": _prepare_add,
    "MUL": _prepare_mul,
    "SOFTMAX": _prepare_softmax,
    "QUANTIZE": _prepare_quantize,
    "DEQUANTIZE": _prepare_dequantize,
    "RESHAPE": _prepare_reshape,
    "PAD": _prepare_pad,
    "RESIZE_BILINEAR": _prepare_resize_bilinear,
    "RESIZE_NEAREST_NEIGHBOR": _prepare_resize_nearest,
}
