"""Synthetic scenes and the one video writer of the tests."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

SAFE_BOX = (190, 35, 270, 115)  # u0, v0, u1, v1: centre (230, 75)


def texture(h: int, w: int, seed: int = 0, std: float = 8.0) -> np.ndarray:
    """Smooth ground-like texture (blurred noise, zero mean): what the frame gate expects of a picture."""
    t = cv2.GaussianBlur(np.random.default_rng(seed).normal(0, 1, (h, w)).astype(np.float32), (0, 0), 2)
    return t * (std / t.std())


def scene(
    width: int = 320,
    height: int = 240,
    safe_box: tuple[int, int, int, int] | None = SAFE_BOX,
    frame: int = 0,
) -> np.ndarray:
    """Dark (unsafe) textured ground with one bright (safe) box (u0, v0, u1, v1), BGR; `frame` adds
    that frame's sensor noise (a live camera never repeats a picture exactly: the frame gate checks)."""
    img = np.full((height, width), 40, np.float32)
    if safe_box is not None:
        u0, v0, u1, v1 = safe_box
        img[v0:v1, u0:u1] = 215
    rng = np.random.default_rng(frame)
    img += texture(height, width) + rng.normal(0, 1.5, img.shape).astype(np.float32)
    return cv2.cvtColor(np.clip(img, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)


def clip(kind: str, n: int = 12, w: int = 160, h: int = 120) -> list[np.ndarray]:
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


def write_video(path: Path, frames: Sequence[np.ndarray], fps: float = 10.0) -> Path:
    """Write BGR frames as an MJPG .avi (or mp4v .mp4) that OpenCV can read back."""
    h, w = frames[0].shape[:2]
    fourcc = cv2.VideoWriter_fourcc(*("mp4v" if path.suffix == ".mp4" else "MJPG"))
    writer = cv2.VideoWriter(str(path), fourcc, fps, (w, h))
    assert writer.isOpened(), f"cannot write {path}"
    for f in frames:
        writer.write(f)
    writer.release()
    return path


def write_static_video(path: Path, frames: int = 200, fps: float = 20.0, **kw: object) -> Path:
    """A video of the static `scene(**kw)`, each frame with its own sensor noise."""
    return write_video(path, [scene(frame=i, **kw) for i in range(frames)], fps)  # type: ignore[arg-type]
