"""`BrightIsSafe`: a fake model whose P(safe) is the brightness of its input."""

from __future__ import annotations

import time

import numpy as np

from payload.model.backend import Backend, InferenceResult, TensorSpec


class BrightIsSafe(Backend):
    """A 'model' whose P(safe) is the brightness of the input: bright = safe, dark = danger.

    Channel order (danger, safe) as in the default metadata; `delay_s` imitates invoke time
    (sleeping releases the GIL as a real invoke does).
    """

    def __init__(
        self, size: int = 64, dtype: type = np.uint8, delay_s: float = 0.0, name: str = "fake"
    ) -> None:
        zp = 0 if dtype is np.uint8 else -128
        self.name = name
        self.input = TensorSpec("image", (1, size, size, 1), np.dtype(dtype), 1.0 / 255.0, zp)
        self.outputs = [TensorSpec("probs", (1, size, size, 2), np.dtype(np.float32), 0.0, 0)]
        self.delay_s = delay_s
        self.calls = 0

    def infer(self, frame: np.ndarray) -> InferenceResult:
        t0 = time.perf_counter()
        if self.delay_s:
            time.sleep(self.delay_s)
        x = self.input.dequantize(frame.reshape(self.input.shape))[0, :, :, 0]
        probs = np.stack([1.0 - x, x], axis=-1).astype(np.float32)
        self.calls += 1
        return InferenceResult({"probs": probs[None]}, probs, (time.perf_counter() - t0) * 1e3)
