"""The in-memory model graph: what the .tflite reader produces and what kernels and the executor consume.

This module is the contract between `payload.model.reader` (flatbuffer -> Graph), `payload.model.ops`
(Operator -> prepared kernel call) and `payload.model.executor` (runs the prepared ops in order).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

# A prepared op: its input arrays (constants included, None for an absent optional input) -> its outputs.
Kernel = Callable[[list[np.ndarray | None]], list[np.ndarray]]


@dataclass(frozen=True)
class Quantization:
    """Affine quantization `real = scale * (q - zero_point)`; per-channel when `scale` has length > 1."""

    scale: np.ndarray  # float32, shape [n]
    zero_point: np.ndarray  # int64, shape [n]
    axis: int = 0  # quantized_dimension (used when per-channel)

    @property
    def per_channel(self) -> bool:
        """Whether there is more than one scale."""
        return self.scale.size > 1

    @property
    def scalar(self) -> tuple[float, int]:
        """(scale, zero_point) of a per-tensor quantization."""
        return float(self.scale[0]), int(self.zero_point[0])


@dataclass
class Tensor:
    """One tensor of the (single) subgraph. `data` is set for constants, already typed and shaped."""

    index: int
    name: str
    shape: tuple[int, ...]
    dtype: np.dtype
    quant: Quantization | None = None
    data: np.ndarray | None = None
    shape_signature: tuple[int, ...] | None = None  # -1 entries mean a dynamic dimension

    @property
    def is_constant(self) -> bool:
        """Whether the tensor has data in the file (weights, biases, shapes)."""
        return self.data is not None

    @property
    def nbytes(self) -> int:
        """Bytes of the tensor's elements."""
        return int(np.prod(self.shape, dtype=np.int64)) * np.dtype(self.dtype).itemsize


@dataclass
class Operator:
    """One operator. `inputs` holds tensor indices in schema order, -1 for an absent optional input.

    `options` holds the builtin options with snake_case keys; enums as their schema names, e.g.
    `{"padding": "SAME", "stride_w": 1, "stride_h": 1, "dilation_w_factor": 1,
    "dilation_h_factor": 1, "fused_activation_function": "RELU"}`.
    """

    index: int
    opcode: str  # builtin operator name, e.g. "CONV_2D" (after max(builtin, deprecated_builtin) rule)
    version: int
    inputs: tuple[int, ...]
    outputs: tuple[int, ...]
    options: dict[str, Any] = field(default_factory=dict)


@dataclass
class Graph:
    """A loaded model: the first subgraph's tensors and operators in execution order."""

    tensors: list[Tensor]
    operators: list[Operator]
    inputs: tuple[int, ...]
    outputs: tuple[int, ...]
    description: str = ""
    metadata: dict[str, bytes] = field(default_factory=dict)
    schema_version: int = 3

    def input_tensors(self) -> list[Tensor]:
        """The graph's input tensors in order."""
        return [self.tensors[i] for i in self.inputs]

    def output_tensors(self) -> list[Tensor]:
        """The graph's output tensors in order."""
        return [self.tensors[i] for i in self.outputs]


def op_label(op: Operator) -> str:
    """`op 3 CONV_2D v3`: how errors and profiles name an operator."""
    return f"op {op.index} {op.opcode} v{op.version}"


def unique_names(named: Iterable[tuple[str, int]]) -> list[str]:
    """Names of (name, index) pairs in order; a repeated name gets `:index` (how outputs are keyed)."""
    names: list[str] = []
    for name, i in named:
        name = name or f"tensor_{i}"
        names.append(f"{name}:{i}" if name in names else name)
    return names
