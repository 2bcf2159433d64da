"""What `payload info` shows about a model: tensors, ops, parameters, MACs, memory, Edge TPU fit.

Pure functions of a Graph; `format_text` and `ModelSummary.to_dict` are the two renderings.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from payload.errors import ModelError
from payload.model.checks import check_dataflow, validate_graph
from payload.model.edgetpu import EdgeTPUReport, edgetpu_report
from payload.model.executor import plan_buffers
from payload.model.graph import Graph, Operator, Tensor


@dataclass(frozen=True)
class TensorInfo:
    """A model input or output as the user needs to feed or read it."""

    index: int
    name: str
    shape: tuple[int, ...]
    dtype: str
    scale: tuple[float, ...]
    zero_point: tuple[int, ...]


@dataclass(frozen=True)
class OpCount:
    """One row of the op table: an (opcode, version), how many, and their MACs."""

    opcode: str
    version: int
    count: int
    macs: int


@dataclass(frozen=True)
class ModelSummary:
    """Everything `payload info` prints. MACs count multiply-accumulates of conv-like ops per frame."""

    description: str
    inputs: tuple[TensorInfo, ...]
    outputs: tuple[TensorInfo, ...]
    operators: tuple[OpCount, ...]  # one row per (opcode, version), in first-use order
    num_operators: int
    num_tensors: int
    parameter_bytes: int
    macs: int
    activation_peak_bytes: int  # widest cut of live activations under the executor's buffer plan
    edgetpu: EdgeTPUReport
    numpy_backend: str  # "runs" or why the numpy emulator refuses the model

    def to_dict(self) -> dict[str, Any]:
        """The summary as a JSON-ready dict."""
        d = asdict(self)
        d["inputs"] = [_info_dict(t) for t in self.inputs]
        d["outputs"] = [_info_dict(t) for t in self.outputs]
        d["operators"] = [asdict(o) for o in self.operators]
        d["edgetpu"] = self.edgetpu.to_dict()
        return d


def _info_dict(t: TensorInfo) -> dict[str, Any]:
    d = asdict(t)
    d["shape"] = list(t.shape)
    d["scale"] = list(t.scale)
    d["zero_point"] = list(t.zero_point)
    return d


def tensor_info(t: Tensor) -> TensorInfo:
    """Name, shape, dtype and quantization of a tensor."""
    scale: tuple[float, ...] = ()
    zp: tuple[int, ...] = ()
    if t.quant is not None:
        scale = tuple(float(s) for s in t.quant.scale)
        zp = tuple(int(z) for z in t.quant.zero_point)
    return TensorInfo(t.index, t.name, tuple(int(d) for d in t.shape), np.dtype(t.dtype).name, scale, zp)


def op_macs(op: Operator, graph: Graph) -> int:
    """Multiply-accumulates of one op per frame (0 for ops without a weight product or malformed)."""
    try:
        return _op_macs(op, graph)
    except (IndexError, ValueError):  # unexpected operand count or rank: not a conv we can count
        return 0


def _op_macs(op: Operator, graph: Graph) -> int:
    def shape(i: int) -> tuple[int, ...]:
        return tuple(int(d) for d in graph.tensors[i].shape)  # Python ints: no int32 overflow

    def size(i: int) -> int:
        return math.prod(shape(i))

    code = op.opcode
    if code == "CONV_2D":
        _, kh, kw, cin = shape(op.inputs[1])
        return size(op.outputs[0]) * kh * kw * cin
    if code == "DEPTHWISE_CONV_2D":
        _, kh, kw, _ = shape(op.inputs[1])
        return size(op.outputs[0]) * kh * kw
    if code == "TRANSPOSE_CONV":  # every input pixel scatters a KH x KW x O patch
        cout, kh, kw, _ = shape(op.inputs[1])
        return size(op.inputs[2]) * kh * kw * cout
    if code == "FULLY_CONNECTED":
        cout, cin = shape(op.inputs[1])[-2:]
        return size(op.outputs[0]) // cout * cout * cin
    return 0


def summarize(graph: Graph) -> ModelSummary:
    """The summary of a loaded graph (validates the dataflow first)."""
    check_dataflow(graph)
    counts: Counter[tuple[str, int]] = Counter()
    macs: Counter[tuple[str, int]] = Counter()
    for op in graph.operators:
        key = (op.opcode, op.version)
        counts[key] += 1
        macs[key] += op_macs(op, graph)
    rows = tuple(OpCount(code, ver, n, macs[(code, ver)]) for (code, ver), n in counts.items())
    params = sum(t.nbytes for t in graph.tensors if t.is_constant)
    return ModelSummary(
        description=graph.description,
        inputs=tuple(tensor_info(t) for t in graph.input_tensors()),
        outputs=tuple(tensor_info(t) for t in graph.output_tensors()),
        operators=rows,
        num_operators=len(graph.operators),
        num_tensors=len(graph.tensors),
        parameter_bytes=params,
        macs=sum(macs.values()),
        activation_peak_bytes=plan_buffers(graph).peak_bytes,
        edgetpu=edgetpu_report(graph),
        numpy_backend=_numpy_verdict(graph),
    )


def _numpy_verdict(graph: Graph) -> str:
    try:
        validate_graph(graph)
    except ModelError as exc:
        return f"cannot run: {exc}"
    return "runs"


def human_bytes(n: int) -> str:
    """`n` bytes as B, KiB or MiB."""
    for unit, size in (("MiB", 1 << 20), ("KiB", 1 << 10)):
        if n >= size:
            return f"{n / size:.2f} {unit}"
    return f"{n} B"


def _quant_text(t: TensorInfo) -> str:
    if not t.scale:
        return "not quantized"
    if len(t.scale) == 1:
        return f"scale {t.scale[0]:.6g} zp {t.zero_point[0]}"
    return f"per-channel ({len(t.scale)} scales)"


def format_text(s: ModelSummary, name: str = "") -> str:
    """The human-readable `payload info` report."""
    lines = [f"model: {name}" if name else "model"]
    if s.description:
        lines.append(f"  description: {s.description}")
    for title, tensors in (("inputs", s.inputs), ("outputs", s.outputs)):
        lines.append(f"{title}:")
        for t in tensors:
            lines.append(f"  {t.name}  {t.dtype}{list(t.shape)}  {_quant_text(t)}")
    lines.append(f"operators: {s.num_operators} ({s.num_tensors} tensors)")
    width = max((len(f"{o.opcode} v{o.version}") for o in s.operators), default=0)
    for o in s.operators:
        label = f"{o.opcode} v{o.version}".ljust(width)
        mac = f"  {o.macs / 1e6:10.1f} MMAC" if o.macs else ""
        lines.append(f"  {label}  x{o.count:<3d}{mac}".rstrip())
    lines.append(f"parameters: {s.parameter_bytes} bytes ({human_bytes(s.parameter_bytes)})")
    lines.append(f"MACs per frame: {s.macs} ({s.macs / 1e9:.3f} GMAC)")
    lines.append(f"peak activation memory (numpy backend plan): {human_bytes(s.activation_peak_bytes)}")
    lines.append(f"numpy backend: {s.numpy_backend}")
    lines.extend(format_edgetpu(s.edgetpu))
    return "\n".join(lines)


def format_edgetpu(r: EdgeTPUReport) -> list[str]:
    """The Edge TPU report as text lines."""
    lines = ["edge tpu (from the compiler's published rules; the compiler log is the final word):"]
    for issue in r.model_issues:
        lines.append(f"  model: {issue}")
    if r.cut_index is None:
        lines.append(f"  all {r.mapped_ops} ops map to the Edge TPU")
    else:
        op = r.ops[r.cut_index]
        lines.append(
            f"  {r.mapped_ops} ops map, {r.cpu_ops} run on the CPU: cut at op {op.index} {op.opcode}"
            + (f" ({op.reason})" if op.reason else " (after a model issue)")
        )
    for o in r.ops:
        where = "tpu" if o.on_tpu else "cpu"
        note = o.reason or ("supported, after the cut" if not o.on_tpu else "")
        extra = "; ".join(o.warnings)
        text = "; ".join(x for x in (note, extra) if x)
        lines.append(f"  [{where}] op {o.index:<3d} {o.opcode} v{o.version}" + (f"  {text}" if text else ""))
    fit = "fits" if r.fits_cache else "does NOT fit (the rest streams from the host each frame)"
    lines.append(
        f"  parameters on the TPU: {human_bytes(r.parameter_bytes)} of the "
        f"{human_bytes(r.cache_bytes)} on-chip cache: {fit}"
    )
    return lines
