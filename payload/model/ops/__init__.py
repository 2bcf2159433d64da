"""The op registry and per-op preparation: everything that depends only on the model is computed once.

`OPS` is the one list of what the numpy runtime supports: opcode -> (versions, prepare function);
the graph validator (`payload.model.checks`) and `prepare` both read it. One module per kernel
family, mirroring `payload.model.kernels`.

`prepare(op, graph)` returns a callable taking the op's input arrays (constants included, None for an
absent optional input) and returning its output arrays. The executor calls it per frame. Unary ops on
one 8-bit input (PRELU with per-channel alpha, LEAKY_RELU, RELU*, LOGISTIC, 8-bit QUANTIZE) and the
2-class SOFTMAX become exact lookup tables (`payload.model.lut`); `tables=False` keeps the direct kernels.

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
from typing import NamedTuple

import numpy as np

from payload.errors import ModelError
from payload.model.graph import Graph, Kernel, Operator
from payload.model.ops import activations, conv, elementwise, pool, resize, shape, softmax
from payload.model.ops.context import Ctx


class OpDef(NamedTuple):
    """What the runtime supports of one builtin operator."""

    versions: tuple[int, ...]
    prepare: Callable[[Ctx], Kernel]


OPS: dict[str, OpDef] = {
    "CONV_2D": OpDef((1, 2, 3), conv.prepare_conv2d),
    "DEPTHWISE_CONV_2D": OpDef((1, 2, 3, 4, 5, 6), conv.prepare_depthwise),
    "TRANSPOSE_CONV": OpDef((1, 2, 3, 4), conv.prepare_transpose_conv),
    "FULLY_CONNECTED": OpDef((1, 2, 3, 4, 5, 6, 7, 8, 9), conv.prepare_fully_connected),
    "PRELU": OpDef((1,), activations.prepare_prelu),
    "LEAKY_RELU": OpDef((1, 2), activations.prepare_leaky_relu),
    "RELU": OpDef((1, 2, 3), activations.prepare_relu),
    "RELU6": OpDef((1, 2, 3), activations.prepare_relu),
    "RELU_N1_TO_1": OpDef((1,), activations.prepare_relu),
    "LOGISTIC": OpDef((1, 2, 3), activations.prepare_logistic),
    "MAX_POOL_2D": OpDef((1, 2, 3), pool.prepare_pool),
    "AVERAGE_POOL_2D": OpDef((1, 2, 3), pool.prepare_pool),
    "CONCATENATION": OpDef((1, 2, 3), elementwise.prepare_concatenation),
    "ADD": OpDef((1, 2, 3, 4, 5), elementwise.prepare_add),
    "MUL": OpDef((1, 2, 3, 4, 5, 6), elementwise.prepare_mul),
    "SOFTMAX": OpDef((1, 2, 3), softmax.prepare_softmax),
    "QUANTIZE": OpDef((1, 2, 3), elementwise.prepare_quantize),
    "DEQUANTIZE": OpDef((1, 2, 3, 4, 5, 6), elementwise.prepare_dequantize),
    "RESHAPE": OpDef((1, 2, 3), shape.prepare_reshape),
    "PAD": OpDef((1, 2, 3, 4), shape.prepare_pad),
    "RESIZE_BILINEAR": OpDef((1, 2, 3, 4), resize.prepare_resize_bilinear),
    "RESIZE_NEAREST_NEIGHBOR": OpDef((1, 2, 3, 4), resize.prepare_resize_nearest),
}


def op_def(op: Operator) -> OpDef:
    """The registry entry for `op`; ModelError naming the op if the numpy runtime cannot run it."""
    where = f"op {op.index} {op.opcode}"
    if op.opcode == "CUSTOM":
        code = op.options.get("custom_code", "")
        hint = "; an Edge TPU-compiled model runs on the edgetpu backend" if "edgetpu" in code else ""
        raise ModelError(f"{where}: custom operator {code!r} is not supported by the numpy runtime{hint}")
    spec = OPS.get(op.opcode)
    if spec is None:
        raise ModelError(f"{where}: operator {op.opcode} is not supported by the numpy runtime")
    if op.version not in spec.versions:
        raise ModelError(f"{where}: version {op.version} is not supported (supported: {list(spec.versions)})")
    return spec


def prepare(op: Operator, graph: Graph, *, tables: bool = True) -> Kernel:
    """Precompute everything for `op` and return its per-frame kernel call."""
    spec = op_def(op)
    try:
        with np.errstate(all="ignore"):  # hostile scales overflow float32; caught below as bad multipliers
            return spec.prepare(Ctx(op, graph, tables=tables))
    except ModelError:
        raise
    except (ValueError, TypeError, IndexError, KeyError, ZeroDivisionError, OverflowError) as exc:
        raise ModelError(f"op {op.index} {op.opcode}: invalid parameters ({exc})") from None
