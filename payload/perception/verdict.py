"""The paper's site verdict: central square, majority vote per frame, fraction of safe frames.

The central square's side is `square * min(H, W)` of the mask when `square <= 1`, otherwise
`square` pixels (the caller converts source pixels to mask pixels). A frame judges the site safe
when strictly more than half of the square's pixels are safe (a tie is unsafe). The running safety
prediction is the fraction of frames judged safe so far; the video's verdict is safe when that
fraction is >= 0.5 (and no frame at all is not safe).
"""

from __future__ import annotations

import numpy as np

VERDICT_THRESHOLD = 0.5


def central_square(shape: tuple[int, ...], side: float) -> tuple[int, int, int, int]:
    """(y0, y1, x0, x1) of the centred square of `side` (fraction if <= 1, else pixels), clipped."""
    h, w = int(shape[0]), int(shape[1])
    if side <= 0:
        raise ValueError(f"central square side {side} must be > 0")
    px = side * min(h, w) if side <= 1 else side
    n = int(min(max(1, round(px)), h, w))
    y0 = (h - n) // 2
    x0 = (w - n) // 2
    return y0, y0 + n, x0, x0 + n


def safe_fraction(unsafe: np.ndarray, box: tuple[int, int, int, int]) -> float:
    """Fraction of safe pixels of `unsafe` inside `box`."""
    y0, y1, x0, x1 = box
    region = unsafe[y0:y1, x0:x1]
    return 1.0 - float(np.count_nonzero(region)) / region.size


def square_is_safe(fraction_safe: float) -> bool:
    """Majority rule: strictly more than half of the square is safe."""
    return fraction_safe > 0.5


def video_verdict(prediction: float) -> bool:
    """Safe when the fraction of frames judged safe is >= 0.5."""
    return prediction >= VERDICT_THRESHOLD


class SiteVote:
    """Running safety prediction: the fraction of frames so far whose square was judged safe."""

    def __init__(self) -> None:
        self.frames = 0
        self.safe_frames = 0

    def reset(self) -> None:
        self.frames = 0
        self.safe_frames = 0

    def update(self, frame_safe: bool) -> float:
        self.frames += 1
        self.safe_frames += bool(frame_safe)
        return self.prediction

    @property
    def prediction(self) -> float:
        return self.safe_frames / self.frames if self.frames else 0.0

    @property
    def verdict(self) -> bool:
        return self.frames > 0 and video_verdict(self.prediction)
