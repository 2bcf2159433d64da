"""`Ctx`: one op's tensors and options, with accessors that raise ModelError naming the op."""

from __future__ import annotations

import numpy as np

from payload.errors import ModelError
from payload.model.graph import Graph, Operator, Tensor
from payload.model.kernels.quant import QRANGE, activation_range


class Ctx:
    """Accessors for one op's tensors that raise ModelError naming the op.

    tables: build exact lookup tables where the op allows (`payload.model.lut`); False gives the
    direct kernels (for cross-checks).
    """

    def __init__(self, op: Operator, graph: Graph, *, tables: bool = True) -> None:
        self.op = op
        self.graph = graph
        self.tables = tables
        self.where = f"op {op.index} {op.opcode}"

    def fail(self, reason: str) -> ModelError:
        """A ModelError naming the op."""
        return ModelError(f"{self.where}: {reason}")

    def input(self, pos: int, *, required: bool = True) -> Tensor | None:
        """Input tensor `pos` (None if optional and absent)."""
        if pos >= len(self.op.inputs) or self.op.inputs[pos] == -1:
            if required:
                raise self.fail(f"missing input {pos}")
            return None
        return self.graph.tensors[self.op.inputs[pos]]

    def output(self, pos: int = 0) -> Tensor:
        """Output tensor `pos`."""
        if pos >= len(self.op.outputs):
            raise self.fail(f"missing output {pos}")
        return self.graph.tensors[self.op.outputs[pos]]

    def const(self, pos: int, what: str) -> np.ndarray:
        """The data of constant input `pos`."""
        t = self.input(pos)
        if t.data is None:
            raise self.fail(f"{what} (tensor {t.name!r}) must be a constant")
        return t.data

    def qparams(self, t: Tensor) -> tuple[float, int]:
        """(scale, zero point) of a per-tensor-quantized tensor."""
        if t.quant is None:
            raise self.fail(f"tensor {t.name!r} has no quantization parameters")
        if t.quant.per_channel:
            raise self.fail(f"tensor {t.name!r} must be per-tensor quantized")
        return t.quant.scalar

    def eight_bit(self, t: Tensor) -> np.dtype:
        """The tensor's dtype, which must be int8 or uint8."""
        if t.dtype not in QRANGE:
            raise self.fail(f"tensor {t.name!r} is {t.dtype.name}, expected int8 or uint8")
        return t.dtype

    def opt(self, key: str, default=None):
        """An option of the op."""
        return self.op.options.get(key, default)

    def activation(self, out: Tensor) -> tuple[int, int]:
        """Clamp range of the op's fused activation on `out`."""
        act = self.opt("fused_activation_function", "NONE")
        s, zp = self.qparams(out)
        try:
            return activation_range(act, s, zp, out.dtype)
        except ValueError:
            raise self.fail(f"fused activation {act} is not supported") from None

    def same_shape(self, a: Tensor, b: Tensor) -> None:
        """Require `b` (the output) to have `a`'s shape and type."""
        if tuple(a.shape) != tuple(b.shape):
            raise self.fail(f"output shape {list(b.shape)} != input shape {list(a.shape)}")
        if a.dtype != b.dtype:
            raise self.fail(f"output type {b.dtype.name} != input type {a.dtype.name}")
