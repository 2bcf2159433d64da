"""Run a loaded Graph with the numpy kernels: validate and prepare once, then execute ops in order.

Buffer plan: every non-constant tensor gets a slot; constants are bound once at load. The plan
records each tensor's last consumer so a frame's intermediates are released as soon as nothing
reads them any more (peak memory is the widest cut of the graph, not the sum of all tensors).
Kernels return their outputs (the `ops.prepare` contract), so numpy owns the allocations; the
executor never copies an activation. Ops that are functions of one 8-bit value per channel (or of
a 2-class pixel) run as exact lookup tables computed with their own kernel (`payload.model.lut`).
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from payload.errors import InputError, ModelError, PayloadError
from payload.model.checks import check_dataflow
from payload.model.graph import Graph, Kernel, Operator, op_label, unique_names
from payload.model.lut import TableKernel


@dataclass(frozen=True)
class BufferPlan:
    """Tensor lifetimes: which activations to drop after each op, and the peak live bytes."""

    release_after: tuple[tuple[int, ...], ...]  # per op: tensor indices whose last reader it is
    peak_bytes: int  # largest sum of live activation bytes at any op (inputs + outputs)
    total_bytes: int  # sum of all activation bytes (what keeping everything would cost)


def plan_buffers(graph: Graph, keep: Sequence[int] = ()) -> BufferPlan:
    """Lifetimes of the activations of `graph` (pure; `check_dataflow` first).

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
    (`op_ms`, in op order) on each run. prepare: the kernel factory (default: the numpy kernels,
    `payload.model.ops.prepare`). lookup_tables: let the numpy kernels run elementwise 8-bit ops and
    the 2-class SOFTMAX as exact tables (`payload.model.lut`; False: the direct kernels, for
    cross-checks); `lut_ops` lists the ops that run that way.
    """

    def __init__(
        self,
        graph: Graph,
        *,
        preserve_all: bool = False,
        profile: bool = False,
        prepare: Prepare | None = None,
        lookup_tables: bool = True,
    ) -> None:
        check_dataflow(graph)
        self.graph = graph
        self.preserve_all = preserve_all
        self.profile = profile
        if prepare is None:
            from payload.model import ops  # the kernels; imported here so importing executor stays cheap

            prepare = functools.partial(ops.prepare, tables=lookup_tables)
        self._kernels = [_prepare(op, graph, prepare) for op in graph.operators]
        self.lut_ops = [k for k, kernel in enumerate(self._kernels) if isinstance(kernel, TableKernel)]
        keep = [t.index for t in graph.tensors] if preserve_all else ()
        self.plan = plan_buffers(graph, keep)
        self._slots: list[np.ndarray | None] = [t.data for t in graph.tensors]
        self._constant = [t.is_constant for t in graph.tensors]
        self._activations = [t.index for t in graph.tensors if not t.is_constant]
        self._op_inputs = [tuple(op.inputs) for op in graph.operators]
        self._op_outputs = [tuple(op.outputs) for op in graph.operators]
        self.output_names = unique_names((graph.tensors[i].name, i) for i in graph.outputs)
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
        return {i: v for i, v in enumerate(self._slots) if v is not None and not self._constant[i]}

    def profile_table(self) -> list[tuple[str, float]]:
        """(op label, ms of the last run) in op order; needs profile=True."""
        return [(op_label(op), ms) for op, ms in zip(self.graph.operators, self.op_ms, strict=True)]
