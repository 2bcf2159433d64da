"""Frame-quality gate: a frame the model cannot be trusted on is unsafe, whatever the model says.

A model that calls a black frame safe is not wrong by its own lights: it never saw a covered lens.
So before any verdict each frame is checked for what makes a picture untrustworthy:

- exposure: too much of it clipped dark or bright (night, a covered lens, the sun in the lens);
- contrast and detail: too flat (fog, a uniform field of view) or too blurred for the model to judge;
- synthetic patterns: 1-D stripes (one gradient direction missing) and pixel noise (no correlation
  between neighbours: a dead or disconnected sensor);
- decode damage: many large flat blocks, a torn frame (one row jump far above the others);
- a frame size that changed, and a frozen picture (identical content for longer than `frozen_s`:
  a live stream that repeats its last frame; a hovering camera still shows sensor noise).

The statistics are computed on a small grey copy (long side `WORK_SIDE` px, area-averaged), so the
thresholds mean the same at any camera resolution. `frame_stats` and `judge` are pure; `FrameGate`
holds the only state (the reference size and the frozen-frame clock). Thresholds live in
`[frame_gate]` (`payload.config.FrameGateConfig`); their defaults are measured on real imagery
by `benchmarks/frame_gate.py`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np

from payload.config import FrameGateConfig

WORK_SIDE = 320  # the statistics' working resolution (long side, px)
BLOCK = 8  # flat-block size at the working resolution (48 px at 1920 wide)
FROZEN_STEP_SIDE = 160  # the frozen check compares a strided (not averaged: noise kept) copy


@dataclass(frozen=True)
class FrameStats:
    """What the gate measures on one frame (grey levels 0..255 at the working resolution)."""

    dark_fraction: float  # pixels <= dark_level
    bright_fraction: float  # pixels >= bright_level
    contrast: float  # standard deviation
    detail: float  # mean |Laplacian|
    isotropy: float  # min/max of the mean |gradient| along x and along y (0: 1-D stripes)
    correlation: float  # correlation of horizontally adjacent pixels (about 0: pixel noise)
    flat_blocks: float  # fraction of BLOCK x BLOCK blocks with std < 0.5 (not clipped ones)
    tear: float  # largest row-to-row jump over the median one

    def as_dict(self) -> dict[str, float]:
        return {k: round(v, 4) for k, v in asdict(self).items()}


def work_gray(frame: np.ndarray) -> np.ndarray:
    """A float32 grey copy with long side WORK_SIDE (area-averaged), of a BGR/BGRA/grey uint8 frame."""
    img = frame
    if img.ndim == 3 and img.shape[2] in (3, 4):  # grey first: resizing one channel is 3x cheaper
        code = cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        img = cv2.cvtColor(np.ascontiguousarray(img), code)
    elif img.ndim == 3:
        img = np.ascontiguousarray(img[:, :, 0])
    h, w = img.shape
    scale = WORK_SIDE / max(h, w)
    if scale < 1:
        size = (max(1, round(w * scale)), max(1, round(h * scale)))
        img = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
    return img.astype(np.float32)


def frame_stats(g: np.ndarray, dark_level: int = 10, bright_level: int = 245) -> FrameStats:
    """The gate's statistics of a working grey image (see `work_gray`); about a millisecond."""
    h, w = g.shape
    n = g.size
    dark = float(np.count_nonzero(g <= dark_level)) / n
    bright = float(np.count_nonzero(g >= bright_level)) / n
    var = float(g.var())
    contrast = var**0.5
    detail = float(np.abs(cv2.Laplacian(g, cv2.CV_32F, ksize=1)).mean()) if min(h, w) >= 3 else 0.0
    dx = np.diff(g, axis=1) if w > 1 else np.zeros((h, 1), np.float32)
    dy = np.abs(np.diff(g, axis=0)) if h > 1 else np.zeros((1, w), np.float32)
    gx, gy = float(np.abs(dx).mean()), float(dy.mean())
    isotropy = min(gx, gy) / max(gx, gy) if max(gx, gy) > 0 else 0.0
    # neighbour correlation from var(a - b) = var(a) + var(b) - 2 cov(a, b), with var(a) ~ var(b) ~ var
    corr = 1.0 - float(dx.var()) / (2.0 * var) if var > 0 else 1.0
    bh, bw = h // BLOCK, w // BLOCK
    if bh and bw:
        sub = g[: bh * BLOCK, : bw * BLOCK]
        mean = cv2.resize(sub, (bw, bh), interpolation=cv2.INTER_AREA)  # exact block means
        mean_sq = cv2.resize(sub * sub, (bw, bh), interpolation=cv2.INTER_AREA)
        flat_std = mean_sq - mean * mean < 0.25  # block std < 0.5
        clipped = (mean <= dark_level) | (mean >= bright_level)  # counted by exposure instead
        flat = float(np.count_nonzero(flat_std & ~clipped)) / mean.size
    else:
        flat = 0.0
    rows = dy.mean(axis=1) if h > 2 else np.zeros(1)
    tear = float(rows.max()) / max(float(np.median(rows)), 1.0)
    return FrameStats(dark, bright, contrast, detail, isotropy, corr, flat, tear)


def judge(s: FrameStats, cfg: FrameGateConfig) -> str:
    """'' for a frame the model may judge, else the first reason it may not (short, for STATUSTEXT)."""
    if s.dark_fraction > cfg.max_dark_fraction:
        return "underexposed"
    if s.bright_fraction > cfg.max_bright_fraction:
        return "overexposed"
    if s.contrast < cfg.min_contrast:
        return "no contrast"
    if s.detail < cfg.min_detail:
        return "no detail or blurred"
    if s.correlation < cfg.min_correlation:
        return "pixel noise"
    if s.isotropy < cfg.min_isotropy:
        return "stripes"
    if s.flat_blocks > cfg.max_flat_blocks:
        return "damaged (flat blocks)"
    if s.tear > cfg.max_tear:
        return "damaged (torn)"
    return ""


@dataclass(frozen=True)
class GateResult:
    """The gate's answer for one frame: `reason` is '' when the frame may be judged."""

    reason: str
    stats: FrameStats | None = None

    @property
    def ok(self) -> bool:
        return not self.reason


class FrameGate:
    """The per-frame checks plus the two that need history: a changed size and a frozen picture."""

    def __init__(self, cfg: FrameGateConfig) -> None:
        self.cfg = cfg
        self._shape: tuple[int, ...] | None = None
        self._previous: np.ndarray | None = None
        self._same_since: float | None = None
        self._previous_t = 0.0
        self.rejected: dict[str, int] = {}

    def reset(self) -> None:
        """A new video or flight: forget the size and the frozen clock (not the counts)."""
        self._shape = None
        self._previous = None
        self._same_since = None

    def check(
        self, frame: np.ndarray | None, timestamp: float, shape: tuple[int, ...] | None = None
    ) -> GateResult:
        """Check one frame (or, with `frame` None, only its `shape`); counts every rejection."""
        shape = tuple(frame.shape) if frame is not None else tuple(shape or ())
        result = self._check(frame, timestamp, shape)
        if result.reason:
            self.rejected[result.reason] = self.rejected.get(result.reason, 0) + 1
        return result

    def _check(self, frame: np.ndarray | None, t: float, shape: tuple[int, ...]) -> GateResult:
        if not self.cfg.enabled:
            return GateResult("")
        changed = self._shape is not None and shape != self._shape
        self._shape = shape
        if changed:
            self._previous = self._same_since = None
            return GateResult("frame size changed")
        if frame is None:
            return GateResult("")
        if frame.dtype != np.uint8 or frame.ndim not in (2, 3) or min(frame.shape[:2]) < 16:
            return GateResult("not an 8-bit image")
        frozen = self._frozen(frame, t)
        stats = frame_stats(work_gray(frame), self.cfg.dark_level, self.cfg.bright_level)
        reason = judge(stats, self.cfg)
        if not reason and frozen:
            reason = "frozen"
        return GateResult(reason, stats)

    def _frozen(self, frame: np.ndarray, t: float) -> bool:
        """True once the picture has not changed (mean |diff| <= frozen_max_diff) for frozen_s."""
        if self.cfg.frozen_s <= 0:
            return False
        h, w = frame.shape[:2]
        step = max(1, max(h, w) // FROZEN_STEP_SIDE)
        cur = frame[::step, ::step].astype(np.int16)
        prev, self._previous = self._previous, cur
        prev_t, self._previous_t = self._previous_t, t
        if prev is None or prev.shape != cur.shape:
            self._same_since = None
            return False
        if float(np.abs(cur - prev).mean()) > self.cfg.frozen_max_diff:
            self._same_since = None
            return False
        if self._same_since is None:
            self._same_since = prev_t  # the picture has been this one since the previous frame
        return t - self._same_since >= self.cfg.frozen_s
