"""The one graph validator: is a `Graph` well-formed (`check_dataflow`), and can the emulator run it?

`check_dataflow` is what any executor needs (every op reads only constants, graph inputs or earlier
outputs; each tensor is written once); `validate_graph` adds what the numpy runtime and an 8-bit
accelerator need: static shapes, ops and versions in the registry (`payload.model.ops.OPS`), 8-bit
per-tensor-quantized activations. Both raise ModelError naming the first op or tensor at fault.
"""

from __future__ import annotations

import numpy as np

from payload.errors import ModelError
from payload.model.graph import Graph, Operator, Tensor, op_label
from payload.model.kernels.quant import QRANGE

MAX_ACTIVATION_ELEMENTS = 2**28  # per non-constant tensor the emulator will run (1 GiB of int32)
_INT_CONSTANT_OK = (np.dtype(np.int32), np.dtype(np.int64))


def check_dataflow(graph: Graph) -> None:
    """Check the dataflow: every op reads only constants, graph inputs or earlier outputs, writes once."""
    n = len(graph.tensors)
    if not graph.inputs:
        raise ModelError("model has no inputs")
    if not graph.outputs:
        raise ModelError("model has no outputs")
    for role, idxs in (("input", graph.inputs), ("output", graph.outputs)):
        for i in idxs:
            if not 0 <= i < n:
                raise ModelError(f"model {role} refers to tensor {i}, which does not exist ({n} tensors)")
    available = {t.index for t in graph.tensors if t.is_constant} | set(graph.inputs)
    written = set(graph.inputs)
    for op in graph.operators:
        for i in op.inputs:
            if i == -1:
                continue
            if not 0 <= i < n:
                raise ModelError(f"{op_label(op)}: input tensor index {i} out of range (0..{n - 1})")
            if i not in available:
                name = graph.tensors[i].name
                raise ModelError(f"{op_label(op)}: reads tensor {i} '{name}' before any op writes it")
        if not op.outputs or -1 in op.outputs:
            raise ModelError(f"{op_label(op)}: has a missing output tensor")
        for i in op.outputs:
            if not 0 <= i < n:
                raise ModelError(f"{op_label(op)}: output tensor index {i} out of range (0..{n - 1})")
            if graph.tensors[i].is_constant:
                raise ModelError(f"{op_label(op)}: writes constant tensor {i} '{graph.tensors[i].name}'")
            if i in written:
                raise ModelError(f"{op_label(op)}: output tensor {graph.tensors[i].name!r} is written twice")
            written.add(i)
            available.add(i)
    for i in graph.outputs:
        if i not in available:
            raise ModelError(f"model output tensor {i} '{graph.tensors[i].name}' is never written")


def validate_graph(graph: Graph) -> None:
    """Raise ModelError naming the op or tensor if the graph is not a static, 8-bit, supported model."""
    from payload.model.ops import op_def  # ops imports every kernel; keep this module importable alone

    check_dataflow(graph)
    for t in graph.tensors:
        if t.shape_signature is not None and any(d < 0 for d in t.shape_signature):
            raise ModelError(
                f"tensor {t.name!r} has a dynamic shape (shape_signature {list(t.shape_signature)}); "
                "export the model with a fixed batch size and input size"
            )
    for t in graph.tensors:
        if not t.is_constant and 0 in t.shape:
            raise ModelError(f"tensor {t.name!r} is empty (shape {list(t.shape)})")
        if not t.is_constant and int(np.prod(t.shape, dtype=np.int64)) > MAX_ACTIVATION_ELEMENTS:
            raise ModelError(
                f"tensor {t.name!r} has {int(np.prod(t.shape, dtype=np.int64))} elements, too large to run"
            )
    for op in graph.operators:
        op_def(op)
        _check_types(graph, op, f"op {op.index} {op.opcode}")


def _check_types(graph: Graph, op: Operator, where: str) -> None:
    def describe(t: Tensor) -> str:
        return f"tensor {t.name!r} is {t.dtype.name}"

    for pos, i in enumerate(op.inputs):
        if i == -1:
            continue
        t = graph.tensors[i]
        if t.is_constant:
            if t.dtype in QRANGE or t.dtype in _INT_CONSTANT_OK:
                continue
            raise ModelError(
                f"{where}: constant {describe(t)}; float ops are not supported (quantize the model)"
            )
        if op.opcode == "QUANTIZE" and pos == 0 and t.dtype == np.float32:
            continue
        _check_activation(t, where, "input")
    for i in op.outputs:
        t = graph.tensors[i]
        if op.opcode == "DEQUANTIZE" and t.dtype == np.float32:
            continue
        _check_activation(t, where, "output")


def _check_activation(t: Tensor, where: str, role: str) -> None:
    if t.dtype == np.float32 or t.dtype == np.float16 or t.dtype == np.float64:
        raise ModelError(
            f"{where}: {role} tensor {t.name!r} is {t.dtype.name}; float ops are not supported "
            "(convert with full-integer quantization)"
        )
    if t.dtype not in QRANGE:
        raise ModelError(
            f"{where}: {role} tensor {t.name!r} is {t.dtype.name}; only 8-bit activations are supported"
        )
    q = t.quant
    if q is None:
        raise ModelError(f"{where}: {role} tensor {t.name!r} has no quantization parameters")
    if q.per_channel:
        raise ModelError(
            f"{where}: {role} tensor {t.name!r} is per-channel quantized; activations must be per-tensor"
        )
    scale, zp = float(q.scale[0]), int(q.zero_point[0])
    lo, hi = QRANGE[t.dtype]
    if not (np.isfinite(scale) and scale > 0):
        raise ModelError(f"{where}: {role} tensor {t.name!r} has invalid scale {scale}")
    if not lo <= zp <= hi:
        raise ModelError(
            f"{where}: {role} tensor {t.name!r} zero point {zp} is outside the {t.dtype.name} range"
        )
