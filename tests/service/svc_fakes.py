"""Fakes for the service tests: a picklable backend recipe (opened in the worker process), sources."""

from __future__ import annotations

import os
import socket
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from payload.model.backend import Backend, InferenceResult, TensorSpec
from payload.model.metadata import ModelMetadata

SIZE = 64
META = ModelMetadata(name="fake", input_height=SIZE, input_width=SIZE, theta_safe=0.5, theta_danger=0.5)


class BrightIsSafe(Backend):
    """P(safe) = input brightness: the decision follows the scene deterministically."""

    def __init__(self, recipe: FakeRecipe) -> None:
        self.recipe = recipe
        self.name = recipe.label
        self.input = TensorSpec("image", (1, SIZE, SIZE, 1), np.dtype(np.uint8), 1.0 / 255.0, 0)
        self.outputs = [TensorSpec("probs", (1, SIZE, SIZE, 2), np.dtype(np.float32), 0.0, 0)]
        self.calls = 0

    def infer(self, frame: np.ndarray) -> InferenceResult:
        self.calls += 1
        r = self.recipe
        armed = r.mode in ("crash", "hang") or (r.mode.endswith("_once") and not Path(r.marker).exists())
        if armed and self.calls > r.after:
            if r.marker:
                Path(r.marker).touch()
            if r.mode.startswith("crash"):
                os._exit(7)  # what libedgetpu's abort looks like from outside
            time.sleep(3600)  # a stuck invoke
        t0 = time.perf_counter()
        p = frame.reshape(SIZE, SIZE).astype(np.float32) / 255.0
        probs = np.stack([1.0 - p, p], axis=-1)
        return InferenceResult({"probs": probs[None]}, probs, (time.perf_counter() - t0) * 1e3 + 1.0)


@dataclass(frozen=True)
class FakeRecipe:
    """mode: ok | fail_open | crash | hang (every worker, after `after` calls, the worker's warm-up
    invoke included) | crash_once | hang_once (only the first worker: a marker file remembers)."""

    label: str = "fake"
    mode: str = "ok"
    after: int = 3
    marker: str = ""

    def open(self) -> Backend:
        if self.mode == "fail_open":
            raise RuntimeError("no such device")
        return BrightIsSafe(self)


SAFE_BOX = (190, 35, 270, 115)  # u0, v0, u1, v1: centre (230, 75)


def scene(width: int = 320, height: int = 240, safe_box: tuple[int, int, int, int] | None = SAFE_BOX,
          frame: int = 0) -> np.ndarray:
    """Dark (unsafe) textured ground with one bright (safe) box (u0, v0, u1, v1), BGR; `frame` adds
    that frame's sensor noise (a live camera never repeats a picture exactly: the frame gate checks)."""
    img = np.full((height, width), 40, np.float32)
    if safe_box is not None:
        u0, v0, u1, v1 = safe_box
        img[v0:v1, u0:u1] = 215
    rng = np.random.default_rng(frame)
    img += _texture(height, width) + rng.normal(0, 1.5, img.shape).astype(np.float32)
    return cv2.cvtColor(np.clip(img, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)


def _texture(h: int, w: int) -> np.ndarray:
    t = cv2.GaussianBlur(np.random.default_rng(0).normal(0, 1, (h, w)).astype(np.float32), (0, 0), 2)
    return t * (8.0 / t.std())


def write_video(path: Path, frames: int = 200, fps: float = 20.0, **kw: object) -> Path:
    """An MJPG .avi of the static `scene` (OpenCV can always read it back)."""
    img = scene(**kw)  # type: ignore[arg-type]
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (img.shape[1], img.shape[0]))
    for i in range(frames):
        w.write(scene(frame=i, **kw))  # type: ignore[arg-type]
    w.release()
    return path


class SwitchableSource:
    """An in-memory camera at `fps` whose scene the test can switch (safe <-> unsafe) or kill."""

    def __init__(self, fps: float = 20.0) -> None:
        self.name = "switchable"
        self.period = 1.0 / fps
        self.safe = True
        self.switched_ns = 0
        self.alive = True
        self._n = 0
        self._next = time.monotonic()
        self._lock = threading.Lock()

    def set_safe(self, safe: bool) -> None:
        with self._lock:
            self.safe = safe
            self.switched_ns = time.monotonic_ns()

    def read(self) -> np.ndarray | None:
        delay = self._next - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        self._next = max(self._next + self.period, time.monotonic())
        if not self.alive:
            return None
        self._n += 1
        with self._lock:
            return scene(frame=self._n) if self.safe else scene(safe_box=None, frame=self._n)

    def close(self) -> None:
        pass


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
