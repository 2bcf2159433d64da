"""Shared test helpers for perception: a fake backend and small synthetic videos."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest

from payload.model.backend import Backend, InferenceResult, TensorSpec


class FakeBackend(Backend):
    """A 'model' whose P(safe) is the brightness of the input: bright = safe, dark = danger.

    Channel order (danger, safe) as in the default metadata; `delay_s` imitates invoke time
    (sleeping releases the GIL as a real invoke does).
    """

    name = "fake"

    def __init__(self, size: int = 64, dtype: type = np.uint8, delay_s: float = 0.0) -> None:
        zp = 0 if dtype is np.uint8 else -128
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


def write_video(path: Path, frames: list[np.ndarray], fps: float = 10.0) -> Path:
    """Write BGR frames as an MJPG .avi (or mp4v .mp4) that OpenCV can read back."""
    h, w = frames[0].shape[:2]
    fourcc = cv2.VideoWriter_fourcc(*("mp4v" if path.suffix == ".mp4" else "MJPG"))
    writer = cv2.VideoWriter(str(path), fourcc, fps, (w, h))
    assert writer.isOpened(), f"cannot write {path}"
    for f in frames:
        writer.write(f)
    writer.release()
    return path


def texture(h: int, w: int, seed: int = 0, std: float = 8.0) -> np.ndarray:
    """Smooth ground-like texture (blurred noise, zero mean): what the frame gate expects of a picture."""
    t = cv2.GaussianBlur(np.random.default_rng(seed).normal(0, 1, (h, w)).astype(np.float32), (0, 0), 2)
    return t * (std / t.std())


def scene(kind: str, n: int = 12, w: int = 160, h: int = 120) -> list[np.ndarray]:
    """`safe`: bright textured frames; `unsafe`: a dark block in the centre."""
    frames = []
    tex = texture(h, w)
    for i in range(n):
        f = np.full((h, w), 220, np.float32)
        f[:, : 8 + i] = 200  # a little motion so the codec has something to do
        if kind == "unsafe":
            f[h // 4 : 3 * h // 4, w // 4 : 3 * w // 4] = 35
        f = np.clip(f + tex, 0, 255).astype(np.uint8)
        frames.append(cv2.cvtColor(f, cv2.COLOR_GRAY2BGR))
    return frames


@pytest.fixture
def fake_backend() -> Callable[..., FakeBackend]:
    return FakeBackend


@pytest.fixture
def make_video(tmp_path: Path) -> Callable[..., Path]:
    def make(name: str, kind: str = "safe", n: int = 12, fps: float = 10.0) -> Path:
        return write_video(tmp_path / name, scene(kind, n), fps)

    return make
