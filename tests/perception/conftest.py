"""Perception test fixtures: the fake backend and small synthetic videos (from `tests.fakes`)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from tests.fakes.backends import BrightIsSafe
from tests.fakes.video import clip, write_video


@pytest.fixture
def fake_backend() -> Callable[..., BrightIsSafe]:
    return BrightIsSafe


@pytest.fixture
def make_video(tmp_path: Path) -> Callable[..., Path]:
    def make(name: str, kind: str = "safe", n: int = 12, fps: float = 10.0) -> Path:
        return write_video(tmp_path / name, clip(kind, n), fps)

    return make
