"""Run a loaded Graph with the numpy kernels: validate and prepare once, then execute ops in order.

Buffer plan: every non-constant tensor gets a slot; constants are bound once at load. The plan
records each tensor's last consumer so a frame's intermediates are released as soon as nothing
reads them any more (peak memory is the widest cut of the graph, not the sum of all tensors).
Kernels return their outputs (the `ops.prepare` contract), so numpy owns the allocations; the
executor never copies an activation. Ops that are functions of one 8-bit value per channel (or of
a 2-class pixel) are replaced at load by exact lookup tables computed with their own kernel.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from payload.errors import InputError, ModelError, PayloadError
from payload.model.graph import Graph, Operator

Kernel = Callable[[list[np.ndarray | None]], list[np.ndarray]]


@dataclass(frozen=True)
class BufferPlan:
    """Tensor lifetimes: which activations to drop after each op, and the peak live bytes."""

    release_after: tuple[tuple[int, ...], ...]  # per op: tensor indices whose last reader it is
    peak_bytes: int  # largest sum of live activation bytes at any op (inputs + outputs)
    total_bytes: int  # sum of all activation bytes (what keeping everything would cost)


def op_label(op: Operator) -> str:
    """`op 3 CONV_2D v3`: how errors and profiles name an operator."""
    return f"op {op.index} {op.opcode} v{op.version}"


def validate_graph(graph: Graph) -> None:
    """Check the dataflow: every op reads only constants, graph inputs or earlier outputs.

    Raises ModelError naming the first op or tensor at fault.
    """
    n = len(graph.tensors)
    if not graph.inputs:
        raise ModelError("model has no inputs")
    if not graph.outputs:
        raise ModelError("model has no outputs")
    for i in (*graph.inputs, *graph.outputs):
        if not 0 <= i < n:
            raise ModelError(f"model input/output refers to tensor {i}, but there are only {n} tensors")
    available = {t.index for t in graph.tensors if t.is_constant} | set(graph.inputs)
    for op in graph.operators:
        for i in op.inputs:
            if i == -1:
                continue
            if not 0 <= i < n:
                raise ModelError(f"{op_label(op)}: input tensor index {i} out of range (0..{n - 1})")
            if i not in available:
                name = graph.tensors[i].name
                raise ModelError(f"{op_label(op)}: reads tensor {i} '{name}' before any op writes it")
        for i in op.outputs:
            if not 0 <= i < n:
                raise ModelError(f"{op_label(op)}: output tensor index {i} out of range (0..{n - 1})")
            if graph.tensors[i].is_constant:
                raise ModelError(f"{op_label(op)}: writes constant tensor {i} '{graph.tensors[i].name}'")
            available.add(i)
    for i in graph.outputs:
        if i not in available:
            raise ModelError(f"model output tensor {i} '{graph.tensors[i].name}' is never written")


def plan_buffers(graph: Graph, keep: Sequence[int] = ()) -> BufferPlan:
    """Lifetimes of the activations of `graph` (pure; `validate_graph` first).

    Graph outputs and the tensors in `keep` are never released.
    """
    constant = {t.index for t in graph.tensors if t.is_constant}
    pinned = set(graph.outputs) | set(keep)
    last_use: dict[int, int] = {}
    for k, op in enumerate(graph.operators):
        for i in (*op.inputs, *op.outputs):
            if i != -1 and i not in constant:
                last_use[i] = k
    release: list[list[int]] = [[] for _ in graph.operators]
    for i, k in last_use.items():
        if i not in pinned:
            release[k].append(i)

    def nbytes(i: int) -> int:
        return graph.tensors[i].nbytes

    live = {i for i in graph.inputs if i not in constant}
    peak = sum(nbytes(i) for i in live)
    for k, op in enumerate(graph.operators):
        live.update(i for i in op.outputs if i != -1)
        peak = max(peak, sum(nbytes(i) for i in live))
        live.difference_update(release[k])
    total = sum(nbytes(i) for i in last_use.keys() | set(graph.inputs) if i not in constant)
    return BufferPlan(tuple(tuple(sorted(r)) for r in release), peak, total)


Prepare = Callable[[Operator, Graph], Kernel]


def numpy_prepare(op: Operator, graph: Graph) -> Kernel:
    """`payload.model.ops.prepare`, refusing ops outside `ops.SUPPORTED` with a ModelError."""
    from payload.model import ops  # the kernels; imported here so importing executor stays cheap

    if op.opcode not in ops.SUPPORTED:
        raise ModelError(f"{op_label(op)}: operator not supported by the numpy backend")
    return ops.prepare(op, graph)


# Ops whose output element depends only on the input element's value and its channel (constant
# per-channel parameters): with an 8-bit input they are a [C, 256] table lookup.
ELEMENTWISE_8BIT = frozenset({"PRELU", "LEAKY_RELU", "RELU", "RELU6", "RELU_N1_TO_1", "LOGISTIC", "TANH"})
EIGHT_BIT = (np.dtype(np.int8), np.dtype(np.uint8))


def _all_values(dtype: np.dtype) -> np.ndarray:
    lo, hi = (-128, 127) if dtype == np.int8 else (0, 255)
    return np.arange(lo, hi + 1).astype(dtype)


def _probe(vals: np.ndarray, channels: int, rank: int, *, scrambled: bool) -> np.ndarray:
    """Every 8-bit value in every channel: a [.., 256, C] column, or reversed in a [.., 16, 16, C] tile."""
    v = vals[::-1] if scrambled else vals
    block = np.ascontiguousarray(np.broadcast_to(v[:, None], (256, channels)))
    if scrambled and rank >= 3:
        return block.reshape((1,) * (rank - 3) + (16, 16, channels))
    return block.reshape((1,) * (rank - 2) + (256, channels))


def lut_kernel(op: Operator, graph: Graph, kernel: Kernel) -> Kernel | None:
    """`kernel` replaced by a per-channel table lookup, or None where that is not provably the same.

    The table is the kernel's own output on every 8-bit value in every channel, so it is exact by
    construction; it is accepted only if a second probe, with the values laid out differently,
    gives the same table (the op is elementwise and position-independent).
    """
    if op.opcode not in ELEMENTWISE_8BIT or not op.inputs or len(op.outputs) != 1:
        return None
    t = graph.tensors
    x, y = t[op.inputs[0]], t[op.outputs[0]]
    if x.is_constant or np.dtype(x.dtype) not in EIGHT_BIT or np.dtype(y.dtype) not in EIGHT_BIT:
        return None
    if tuple(x.shape) != tuple(y.shape) or len(x.shape) < 2:
        return None
    for i in op.inputs[1:]:  # other operands: constants varying at most along the channel axis
        if i != -1 and (not t[i].is_constant or any(int(d) != 1 for d in t[i].shape[:-1])):
            return None
    rank, channels = len(x.shape), int(x.shape[-1])
    vals = _all_values(np.dtype(x.dtype))
    extra = [t[i].data if i != -1 else None for i in op.inputs[1:]]
    probe_a = _probe(vals, channels, rank, scrambled=False)
    probe_b = _probe(vals, channels, rank, scrambled=True)
    try:
        table_a = np.asarray(kernel([probe_a, *extra])[0]).reshape(256, channels)
        table_b = np.asarray(kernel([probe_b, *extra])[0]).reshape(256, channels)[::-1]
    except Exception:  # the kernel insists on the real shape (or is not elementwise): keep it
        return None
    if table_a.dtype != np.dtype(y.dtype) or not np.array_equal(table_a, table_b):
        return None
    table = np.empty((channels, 256), dtype=y.dtype)
    table[:, vals.view(np.uint8)] = table_a.T
    return _cv2_lookup(table, x.shape) or _numpy_lookup(table)


def _numpy_lookup(table: np.ndarray) -> Kernel:
    """Per-channel table lookup with numpy: index = channel * 256 + byte."""
    flat = table.ravel()
    offsets = np.arange(table.shape[0], dtype=np.intp) * 256

    def run(inputs: list[np.ndarray | None]) -> list[np.ndarray]:
        idx = inputs[0].view(np.uint8).astype(np.intp)
        if table.shape[0] > 1:
            idx += offsets
        return [flat.take(idx)]

    return run


def _cv2_lookup(table: np.ndarray, shape: tuple[int, ...]) -> Kernel | None:
    """The same lookup through OpenCV's multi-channel LUT (2-4x faster); None without cv2."""
    channels = table.shape[0]
    if channels > 512:  # OpenCV's channel limit
        return None
    try:
        import cv2
    except ImportError:
        return None
    lut = np.ascontiguousarray(table.T.reshape(1, 256, channels)).view(np.uint8)
    rows_shape = (-1, int(shape[-2]) if len(shape) >= 3 else 1, channels)
    dtype = table.dtype

    def run(inputs: list[np.ndarray | None]) -> list[np.ndarray]:
        x = np.ascontiguousarray(inputs[0])
        out = cv2.LUT(x.view(np.uint8).reshape(rows_shape), lut)
        return [out.view(dtype).reshape(x.shape)]

    return run


def pair_table_kernel(op: Operator, graph: Graph, kernel: Kernel) -> Kernel | None:
    """A 2-class SOFTMAX (8-bit, last axis of 2) as a 65536-entry table over the pair of inputs.

    Each output pixel depends only on its own two inputs, so the kernel run once over all 65536
    pairs is the whole function; a second, reversed probe must give the same table.
    """
    if op.opcode != "SOFTMAX" or len(op.outputs) != 1:
        return None
    t = graph.tensors
    x, y = t[op.inputs[0]], t[op.outputs[0]]
    if x.is_constant or np.dtype(x.dtype) not in EIGHT_BIT or np.dtype(y.dtype) not in EIGHT_BIT:
        return None
    if tuple(x.shape) != tuple(y.shape) or len(x.shape) < 2 or int(x.shape[-1]) != 2:
        return None
    vals = _all_values(np.dtype(x.dtype))
    pairs = np.stack(np.meshgrid(vals, vals, indexing="ij"), axis=-1).reshape(65536, 2)  # byte-major
    rank = len(x.shape)
    scrambled = np.ascontiguousarray(pairs[::-1])
    scrambled_shape = (1,) * (rank - 3) + (256, 256, 2) if rank >= 3 else (65536, 2)
    try:
        table = np.asarray(kernel([pairs.reshape((1,) * (rank - 2) + (65536, 2))])[0]).reshape(65536, 2)
        check = np.asarray(kernel([scrambled.reshape(scrambled_shape)])[0]).reshape(65536, 2)[::-1]
    except Exception:  # not row-wise after all, or shape-bound: keep the kernel
        return None
    if table.dtype != np.dtype(y.dtype) or not np.array_equal(table, check):
        return None
    order = (vals.view(np.uint8).astype(np.intp)[:, None] * 256 + vals.view(np.uint8)[None, :]).ravel()
    lut = np.empty((65536, 2), dtype=y.dtype)
    lut[order] = table

    def run(inputs: list[np.ndarray | None]) -> list[np.ndarray]:
        b = inputs[0].view(np.uint8)
        idx = b[..., 0].astype(np.intp)
        idx <<= 8
        idx += b[..., 1]
        return [lut.take(idx, axis=0)]

    return run


def _prepare(op: Operator, graph: Graph, prepare: Prepare) -> Kernel:
    try:
        return prepare(op, graph)
    except PayloadError:
        raise
    except Exception as exc:  # a kernel's Prepare rejecting odd parameters must not escape as a crash
        raise ModelError(f"{op_label(op)}: cannot prepare: {type(exc).__name__}: {exc}") from None


class Executor:
    """A prepared graph. `run` executes one frame; state is only the plan and the prepared kernels.

    preserve_all: keep every intermediate of the last run (`tensor(i)`, `intermediates()`) for
    per-op cross-checks against another interpreter. profile: record per-op wall times
    (`op_ms`, in op order) on each run. prepare: the kernel factory (default: the numpy kernels).
    lookup_tables: run elementwise 8-bit ops (PRELU, LEAKY_RELU, RELU*, LOGISTIC, TANH) and the
    2-class SOFTMAX as exact tables built from their own kernel at load (`lut_kernel`,
    `pair_table_kernel`); `lut_ops` lists the ops that run that way.
    """

    def __init__(
        self,
        graph: Graph,
        *,
        preserve_all: bool = False,
        profile: bool = False,
        prepare: Prepare = numpy_prepare,
        lookup_tables: bool = True,
    ) -> None:
        validate_graph(graph)
        self.graph = graph
        self.preserve_all = preserve_all
        self.profile = profile
        self._kernels = [_prepare(op, graph, prepare) for op in graph.operators]
        self.lut_ops: list[int] = []  # ops running as table lookups
        if lookup_tables:
            for k, op in enumerate(graph.operators):
                lut = lut_kernel(op, graph, self._kernels[k]) or pair_table_kernel(
                    op, graph, self._kernels[k]
                )
                if lut is not None:
                    self._kernels[k] = lut
                    self.lut_ops.append(k)
        keep = [t.index for t in graph.tensors] if preserve_all else ()
        self.plan = plan_buffers(graph, keep)
        self._slots: list[np.ndarray | None] = [t.data for t in graph.tensors]
        self._constant = [t.is_constant for t in graph.tensors]
        self._activations = [t.index for t in graph.tensors if not t.is_constant]
        self._op_inputs = [tuple(op.inputs) for op in graph.operators]
        self._op_outputs = [tuple(op.outputs) for op in graph.operators]
        self.output_names = _unique_names(graph, graph.outputs)
        self.op_ms: list[float] = [0.0] * len(graph.operators)

    def _bind_inputs(self, inputs: Mapping[str | int, np.ndarray] | Sequence[np.ndarray]) -> None:
        g = self.graph
        if isinstance(inputs, np.ndarray):
            inputs = [inputs]
        if isinstance(inputs, Mapping):
            by_name = {g.tensors[i].name: i for i in g.inputs}
            unknown = [k for k in inputs if k not in by_name and k not in g.inputs]
            if unknown:
                raise InputError(f"unknown model input {unknown[0]!r}; inputs are {sorted(by_name)}")
            values = {(by_name.get(k, k)): v for k, v in inputs.items()}
            missing = [g.tensors[i].name for i in g.inputs if i not in values]
            if missing:
                raise InputError(f"model input {missing[0]!r} not given")
            ordered = [values[i] for i in g.inputs]
        else:
            ordered = list(inputs)
            if len(ordered) != len(g.inputs):
                raise InputError(f"model takes {len(g.inputs)} input(s), got {len(ordered)}")
        for i, value in zip(g.inputs, ordered, strict=True):
            t = g.tensors[i]
            value = np.asarray(value)
            if value.dtype != t.dtype or value.shape != tuple(t.shape):
                raise InputError(
                    f"model input '{t.name}' wants {np.dtype(t.dtype).name}{list(t.shape)}, "
                    f"got {value.dtype.name}{list(value.shape)}"
                )
            self._slots[i] = value

    def run(
        self, inputs: Mapping[str | int, np.ndarray] | Sequence[np.ndarray] | np.ndarray
    ) -> dict[str, np.ndarray]:
        """Execute the graph on `inputs` (by name or index, or a list in input order).

        Returns the output tensors by name (a duplicate name gets `:index` appended).
        """
        self._bind_inputs(inputs)
        slots = self._slots
        tensors = self.graph.tensors
        clock = time.perf_counter
        try:
            for k, kernel in enumerate(self._kernels):
                args = [slots[i] if i != -1 else None for i in self._op_inputs[k]]
                t0 = clock() if self.profile else 0.0
                results = kernel(args)
                if self.profile:
                    self.op_ms[k] = (clock() - t0) * 1e3
                outs = self._op_outputs[k]
                if len(results) != len(outs):
                    raise ModelError(
                        f"{op_label(self.graph.operators[k])}: kernel returned {len(results)} outputs, "
                        f"the model declares {len(outs)}"
                    )
                for i, r in zip(outs, results, strict=True):
                    t = tensors[i]
                    if r.shape != t.shape or r.dtype != t.dtype:
                        raise ModelError(
                            f"{op_label(self.graph.operators[k])}: output '{t.name}' came out "
                            f"{r.dtype.name}{list(r.shape)}, the model declares "
                            f"{np.dtype(t.dtype).name}{list(t.shape)}"
                        )
                    slots[i] = r
                for i in self.plan.release_after[k]:
                    slots[i] = None
            return {name: slots[i] for name, i in zip(self.output_names, self.graph.outputs, strict=True)}
        finally:
            if not self.preserve_all:  # also after a failed run: hold no frame between calls
                for i in self._activations:
                    slots[i] = None

    def tensor(self, index: int) -> np.ndarray:
        """A tensor of the last run (needs preserve_all=True for intermediates) or a constant."""
        value = self._slots[index] if 0 <= index < len(self._slots) else None
        if value is None:
            raise KeyError(f"tensor {index} not available (run with preserve_all=True)")
        return value

    def intermediates(self) -> dict[int, np.ndarray]:
        """Every non-constant tensor of the last run by index (preserve_all=True only)."""
        if not self.preserve_all:
            raise RuntimeError("Executor(preserve_all=False) keeps no intermediates")
        return {
            i: v for i, v in enumerate(self._slots) if v is not None and not self._constant[i]
        }

    def profile_table(self) -> list[tuple[str, float]]:
        """(op label, ms of the last run) in op order; needs profile=True."""
        return [(op_label(op), ms) for op, ms in zip(self.graph.operators, self.op_ms, strict=True)]


def _unique_names(graph: Graph, indices: Sequence[int]) -> list[str]:
    names: list[str] = []
    for i in indices:
        name = graph.tensors[i].name or f"tensor_{i}"
        names.append(f"{name}:{i}" if name in names else name)
    return names
