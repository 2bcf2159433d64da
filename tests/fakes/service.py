"""Fakes for the service tests: a picklable backend recipe (opened in the worker process), sources."""

from __future__ import annotations

import os
import socket
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from payload.model.backend import Backend, InferenceResult
from payload.model.metadata import ModelMetadata
from tests.fakes.backends import BrightIsSafe
from tests.fakes.video import scene

SIZE = 64
META = ModelMetadata(name="fake", input_height=SIZE, input_width=SIZE, theta_safe=0.5, theta_danger=0.5)


class RecipeBackend(BrightIsSafe):
    """`BrightIsSafe` at SIZE that crashes or hangs as its `FakeRecipe` says."""

    def __init__(self, recipe: FakeRecipe) -> None:
        super().__init__(SIZE, name=recipe.label)
        self.recipe = recipe

    def infer(self, frame: np.ndarray) -> InferenceResult:
        r = self.recipe
        armed = r.mode in ("crash", "hang") or (r.mode.endswith("_once") and not Path(r.marker).exists())
        if armed and self.calls + 1 > r.after:
            if r.marker:
                Path(r.marker).touch()
            if r.mode.startswith("crash"):
                os._exit(7)  # what libedgetpu's abort looks like from outside
            time.sleep(3600)  # a stuck invoke
        result = super().infer(frame)
        result.invoke_ms += 1.0
        return result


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
        return RecipeBackend(self)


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
    """A UDP port on 127.0.0.1 that is free right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class LatchedLink:
    """An open link latched to autopilot system 1 component 1, for feeding `session.handle` by hand."""

    state = "open"
    system_id = 1
    target_component = 1
    latched = True

    def send(self, msg) -> bool:
        return True
