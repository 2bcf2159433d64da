"""Edge TPU compatibility of a Graph: which ops the compiler would map, where it cuts, cache fit.

The rules follow the Edge TPU compiler's (v16) published op table and model requirements (see
../shared/specs/tflite-int8-kernels.md §6). They are documentation, not measured behaviour: the
real compiler may still refuse an op ("unspecified limitation"), and its log is the final word.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from payload.model.graph import Graph, Operator, Tensor
from payload.model.kernels.quant import QRANGE

ON_CHIP_CACHE_BYTES = 8 * 1024 * 1024  # ~8 MiB of SRAM for cached parameters
SOFTMAX_MAX_ELEMENTS = 16000

# The op table. Ops not listed (LEAKY_RELU, DEQUANTIZE, float ops, ...) stay on the CPU.
SUPPORTED_OPS = frozenset(
    {
        "ADD", "SUB", "MUL", "MAXIMUM", "MINIMUM", "AVERAGE_POOL_2D", "MAX_POOL_2D", "CONCATENATION",
        "CONV_2D", "DEPTHWISE_CONV_2D", "EXPAND_DIMS", "FULLY_CONNECTED", "L2_NORMALIZATION",
        "LOGISTIC", "LSTM", "UNIDIRECTIONAL_SEQUENCE_LSTM", "MEAN", "PACK", "PAD", "PRELU", "QUANTIZE",
        "REDUCE_MAX", "REDUCE_MIN", "RELU", "RELU6", "RELU_N1_TO_1", "RESHAPE", "RESIZE_BILINEAR",
        "RESIZE_NEAREST_NEIGHBOR", "RSQRT", "SLICE", "SOFTMAX", "SPACE_TO_DEPTH", "SPLIT", "SQUEEZE",
        "STRIDED_SLICE", "SUM", "SQUARED_DIFFERENCE", "TANH", "TRANSPOSE", "TRANSPOSE_CONV",
    }
)  # fmt: skip
UNSUPPORTED_HINTS = {
    "LEAKY_RELU": "not in the Edge TPU op table (use PRELU or RELU; check the compiler log)",
    "DEQUANTIZE": "DEQUANTIZE is not supported on the Edge TPU",
}
# Tensors an op may read that are not activations and need not be 8-bit (shapes, biases, paddings).
NON_ACTIVATION_INPUTS = {
    "CONV_2D": {2},
    "DEPTHWISE_CONV_2D": {2},
    "FULLY_CONNECTED": {2},
    "TRANSPOSE_CONV": {0, 3},
    "PAD": {1},
    "RESHAPE": {1},
    "MEAN": {1},
    "SUM": {1},
    "REDUCE_MAX": {1},
    "REDUCE_MIN": {1},
    "RESIZE_BILINEAR": {1},
    "RESIZE_NEAREST_NEIGHBOR": {1},
    "STRIDED_SLICE": {1, 2, 3},
    "SLICE": {1, 2},
    "EXPAND_DIMS": {1},
    "SPLIT": {0},
    "TRANSPOSE": {1},
}


@dataclass(frozen=True)
class OpCompat:
    """One operator's verdict. `on_tpu`: mapped by the compiler (supported and before the cut)."""

    index: int
    opcode: str
    version: int
    supported: bool
    reason: str  # "" when supported; else the first failed constraint
    on_tpu: bool
    warnings: tuple[str, ...] = ()


@dataclass(frozen=True)
class EdgeTPUReport:
    """What `edgetpu_compiler` would be expected to do with a graph."""

    ops: tuple[OpCompat, ...]
    cut_index: int | None  # first op left on the CPU (None: the whole graph maps)
    mapped_ops: int
    cpu_ops: int
    parameter_bytes: int  # constant bytes of the ops that map (what the on-chip cache must hold)
    cache_bytes: int = ON_CHIP_CACHE_BYTES
    model_issues: tuple[str, ...] = field(default_factory=tuple)

    @property
    def fits_cache(self) -> bool:
        """Whether the parameters fit the on-chip cache."""
        return self.parameter_bytes <= self.cache_bytes

    @property
    def fully_mapped(self) -> bool:
        """Whether every op would run on the Edge TPU."""
        return self.cut_index is None and not self.model_issues

    def to_dict(self) -> dict[str, Any]:
        """The report as a JSON-ready dict."""
        d = asdict(self)
        d["ops"] = [asdict(o) | {"warnings": list(o.warnings)} for o in self.ops]
        d["model_issues"] = list(self.model_issues)
        d["fits_cache"] = self.fits_cache
        d["fully_mapped"] = self.fully_mapped
        return d


def _shape(t: Tensor) -> tuple[int, ...]:
    return tuple(int(d) for d in t.shape)


def _only_innermost(shape: tuple[int, ...]) -> bool:
    """True when at most the last dimension is > 1 (an "effectively 1-D" tensor)."""
    return all(d == 1 for d in shape[:-1])


def _rank_ok(shape: tuple[int, ...]) -> bool:
    """Only the 3 innermost dims may be > 1 (so batch must be 1)."""
    return all(d == 1 for d in shape[:-3])


def _tensor_problem(t: Tensor) -> str:
    sig = t.shape_signature
    if sig is not None and any(d < 0 for d in sig):
        return f"tensor '{t.name}' has a dynamic shape {list(sig)}"
    if not t.is_constant and not _rank_ok(_shape(t)):  # weights are exempt (OHWI filters)
        return f"tensor '{t.name}' shape {list(t.shape)}: only the 3 innermost dims may be > 1 (batch 1)"
    return ""


def _activation_problem(t: Tensor) -> str:
    if np.dtype(t.dtype) not in QRANGE:
        return f"tensor '{t.name}' is {np.dtype(t.dtype).name}; the Edge TPU runs 8-bit tensors only"
    if t.quant is None:
        return f"tensor '{t.name}' is not quantized"
    return ""


def _op_specific(op: Operator, graph: Graph) -> tuple[str, list[str]]:
    """(failing constraint or "", warnings) for the op-specific rules of the table."""
    o = op.options
    t = graph.tensors
    act = o.get("fused_activation_function", "NONE") or "NONE"
    code = op.opcode
    warnings: list[str] = []
    if code in ("AVERAGE_POOL_2D", "MAX_POOL_2D", "CONCATENATION") and act not in ("NONE", None):
        return f"fused activation {act} not allowed on {code}", warnings
    if code == "CONCATENATION":
        const = [i for i in op.inputs if i != -1 and t[i].is_constant]
        if const and (len(op.inputs) != 2 or not all(_is_real_zero(t[i]) for i in const)):
            return "a constant concat input needs exactly 2 inputs and an all-zeros constant", warnings
    if code in ("CONV_2D", "DEPTHWISE_CONV_2D"):
        dw, dh = o.get("dilation_w_factor", 1), o.get("dilation_h_factor", 1)
        if dw != dh:
            return f"dilation differs in x ({dw}) and y ({dh})", warnings
    if code == "FULLY_CONNECTED":
        if o.get("weights_format", "DEFAULT") != "DEFAULT":
            return f"weights format {o.get('weights_format')} (only DEFAULT)", warnings
        out = _shape(t[op.outputs[0]])
        if not _only_innermost(out):
            return f"output {list(out)} is not 1-D", warnings
    if code == "SOFTMAX":
        shape = _shape(t[op.inputs[0]])
        n = math.prod(shape)
        if not _only_innermost(shape):
            return f"input {list(shape)} is not 1-D (a per-pixel softmax stays on the CPU)", warnings
        if n > SOFTMAX_MAX_ELEMENTS:
            return f"input has {n} elements (at most {SOFTMAX_MAX_ELEMENTS})", warnings
    if code == "PRELU":
        alpha = _shape(t[op.inputs[1]])
        if not _only_innermost(alpha):
            return f"alpha shape {list(alpha)} is not effectively 1-D (use shared_axes=[1,2])", warnings
    if code in ("RESIZE_BILINEAR", "RESIZE_NEAREST_NEIGHBOR"):
        for i in (op.inputs[0], op.outputs[0]):
            if not _rank_ok(_shape(t[i])):
                return f"tensor '{t[i].name}' is not 3-D", warnings
        warnings.append("resize ops may be left unmapped for precision reasons (check the compiler log)")
    if code in ("PAD", "PACK", "SPLIT", "MEAN", "SUM", "REDUCE_MAX", "REDUCE_MIN"):
        problem = _batch_axis_problem(op, graph)
        if problem:
            return problem, warnings
    if code == "STRIDED_SLICE" and len(op.inputs) > 3:
        strides = t[op.inputs[3]].data
        if strides is None or np.any(strides != 1):
            return "strides other than 1", warnings
    if code == "RESHAPE":
        n = t[op.outputs[0]].nbytes
        if n > 1 << 20:
            warnings.append("large reshapes may not be mapped (check the compiler log)")
    return "", warnings


def _is_real_zero(t: Tensor) -> bool:
    zp = t.quant.scalar[1] if t.quant is not None and not t.quant.per_channel else 0
    return bool(np.all(np.asarray(t.data) == zp))


def _batch_axis_problem(op: Operator, graph: Graph) -> str:
    t = graph.tensors
    code = op.opcode
    if code == "PAD":
        pads = t[op.inputs[1]].data
        if pads is None:
            return "paddings are not constant"
        if len(t[op.inputs[0]].shape) == 4 and np.any(np.asarray(pads)[0] != 0):
            return "padding along the batch dimension"
    elif code == "PACK":
        if int(op.options.get("axis", 0)) == 0:
            return "packing along the batch dimension"
    elif code == "SPLIT":
        axis = t[op.inputs[0]].data
        if axis is not None and int(np.asarray(axis).ravel()[0]) == 0:
            return "splitting along the batch dimension"
    else:
        axes = t[op.inputs[1]].data
        if axes is None:
            return "reduction axes are not constant"
        rank = len(t[op.inputs[0]].shape)
        axes = {int(a) % rank for a in np.asarray(axes).ravel()}
        if 0 in axes and rank == 4:
            return "reduction over the batch dimension"
        if code == "MEAN" and rank - 1 in axes and t[op.inputs[0]].shape[-1] % 4 != 0:
            return "a channel (z) reduction needs a channel count divisible by 4"
    return ""


def check_op(op: Operator, graph: Graph) -> tuple[str, list[str]]:
    """(first failed Edge TPU constraint or "", warnings) for one operator."""
    try:
        return _check_op(op, graph)
    except (IndexError, TypeError, ValueError, AttributeError) as exc:  # operands not as the op needs
        return f"malformed {op.opcode} ({type(exc).__name__}: {exc})", []


def _check_op(op: Operator, graph: Graph) -> tuple[str, list[str]]:
    if op.opcode == "CUSTOM" and op.options.get("custom_code") == "edgetpu-custom-op":
        return "", ["already compiled: an Edge TPU subgraph"]
    if op.opcode not in SUPPORTED_OPS:
        return UNSUPPORTED_HINTS.get(op.opcode, f"{op.opcode} is not in the Edge TPU op table"), []
    skip = NON_ACTIVATION_INPUTS.get(op.opcode, set())
    for pos, i in enumerate(op.inputs):
        if i == -1:
            continue
        tensor = graph.tensors[i]
        problem = _tensor_problem(tensor)
        if not problem and pos not in skip:
            problem = _activation_problem(tensor)
        if problem:
            return problem, []
    for i in op.outputs:
        problem = _tensor_problem(graph.tensors[i]) or _activation_problem(graph.tensors[i])
        if problem:
            return problem, []
    return _op_specific(op, graph)


def edgetpu_report(graph: Graph) -> EdgeTPUReport:
    """The Edge TPU compiler's expected mapping of `graph` (pure).

    The compiler maps the longest supported prefix into one Edge TPU op: from the first
    unsupported op on, everything runs on the CPU even where supported.
    """
    model_issues = []
    for i in graph.inputs:
        problem = _tensor_problem(graph.tensors[i]) or _activation_problem(graph.tensors[i])
        if problem:
            model_issues.append(f"model input: {problem}")
    verdicts: list[OpCompat] = []
    cut: int | None = 0 if model_issues and graph.operators else None
    for k, op in enumerate(graph.operators):
        reason, warnings = check_op(op, graph)
        if reason and cut is None:
            cut = k
        on_tpu = cut is None
        verdicts.append(
            OpCompat(op.index, op.opcode, op.version, not reason, reason, on_tpu, tuple(warnings))
        )
    params: set[int] = set()
    for v, op in zip(verdicts, graph.operators, strict=True):
        if v.on_tpu:
            params.update(i for i in op.inputs if i != -1 and graph.tensors[i].is_constant)
    mapped = sum(v.on_tpu for v in verdicts)
    return EdgeTPUReport(
        ops=tuple(verdicts),
        cut_index=cut,
        mapped_ops=mapped,
        cpu_ops=len(verdicts) - mapped,
        parameter_bytes=sum(graph.tensors[i].nbytes for i in params),
        model_issues=tuple(model_issues),
    )
