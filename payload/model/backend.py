"""The one interface every inference backend (edgetpu, litert, numpy) implements."""

from __future__ import annotations

import abc
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TensorSpec:
    """Name, shape, dtype and per-tensor quantization of a model input or output."""

    name: str
    shape: tuple[int, ...]
    dtype: np.dtype
    scale: float
    zero_point: int

    def dequantize(self, q: np.ndarray) -> np.ndarray:
        """Real values of the quantized `q` (float32)."""
        return (self.scale * (q.astype(np.float32) - self.zero_point)).astype(np.float32)


@dataclass
class InferenceResult:
    """What one `Backend.infer` call returns.

    `outputs`: every raw output tensor under its tensor name (model dtype, batch dim kept).
    `probabilities`: float32 [H, W, C] class probabilities of the first output, batch dim dropped
    (C == 1 for a logistic head). `invoke_ms`: wall time of the interpreter invoke alone.
    """

    outputs: dict[str, np.ndarray]
    probabilities: np.ndarray
    invoke_ms: float


class Backend(abc.ABC):
    """A loaded model ready to run frames. Create through `payload.model.backends.open_backend`."""

    name: str = "?"
    detail: str = ""  # e.g. "xnnpack, 2 threads" or "usb:0"
    notes: list[str]  # why other backends were not chosen (set by `auto`); instances set it

    input: TensorSpec
    outputs: list[TensorSpec]

    @abc.abstractmethod
    def infer(self, frame: np.ndarray) -> InferenceResult:
        """Run one input of the model's input dtype, shaped like `input.shape` or without its batch dim."""

    def close(self) -> None:
        """Release the interpreter/device. Idempotent."""
        return None

    def __enter__(self) -> Backend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
