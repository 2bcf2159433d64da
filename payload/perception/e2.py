"""E2: temporal history that keeps temporally sparse unsafe classifications.

A pixel is unsafe in the E2 output when it was unsafe in any of the last N masks pushed
(the current one included; N = 1 is no history). "Frames" are the frames actually processed: a
live service that drops camera frames counts only the ones it ran.

Registered to the ground when the views are known (the live service's opt-in
`perception.e2_register`; docs/perception.md says why it is off by default): a mask pushed with
its `view` (a homography from mask pixels to the ground plane, from the vehicle's pose and height
at the exposure) is warped into the current frame before the union, so an unsafe spot seen a
moment ago stays where it lies on the ground while the camera moves. Without registration a moving
camera's window smears every hazard along the track and puts the earlier views' hazards where the
ground has moved on. A current pixel is unsafe when any of the four earlier pixels round its
ground point was (bilinear sampling of 0/255, > 0), and when a current pixel spans two or more
earlier ones (the camera climbed) the earlier mask is first dilated by that much, so no lone unsafe
pixel is sampled away. A mask without a view, or a current frame without one, is taken in image
coordinates as in the paper (its site held at the frame centre). Pixels a past frame did not see
take nothing from it. Without any views the window is a per-pixel count of unsafe frames, so a
push costs the same for any N.
"""

from __future__ import annotations

import math
from collections import deque

import cv2
import numpy as np


class TemporalHistory:
    """The union of the last `n` unsafe masks; reset on `reset()` or when the mask shape changes."""

    def __init__(self, n: int = 5) -> None:
        if n < 1:
            raise ValueError(f"E2 history {n} must be >= 1")
        self.n = n
        self._window: deque[tuple[np.ndarray, np.ndarray | None]] = deque()
        self._count: np.ndarray | None = None

    def reset(self) -> None:
        self._window.clear()
        self._count = None

    def __len__(self) -> int:
        return len(self._window)

    def push(self, unsafe: np.ndarray, view: np.ndarray | None = None) -> np.ndarray:
        """Add this frame's unsafe mask (and its mask -> ground homography `view`, when known); return
        the union over the window in this frame's pixels (bool, new array)."""
        if self._count is not None and self._count.shape != unsafe.shape:
            self.reset()
        if self._count is None:
            self._count = np.zeros(unsafe.shape, dtype=np.uint16)
        current = unsafe.astype(np.uint8)
        view = _usable(view)
        self._window.append((current, view))
        self._count += current
        if len(self._window) > self.n:
            self._count -= self._window.popleft()[0]
        if view is None or all(v is None for _, v in list(self._window)[:-1]):
            return self._count > 0
        return self._registered_union(view)

    def _registered_union(self, view: np.ndarray) -> np.ndarray:
        """The union with each earlier mask that has a view warped into the current frame."""
        h, w = self._window[-1][0].shape
        out = self._window[-1][0] > 0
        for past, past_view in list(self._window)[:-1]:
            # current mask pixel -> that frame's mask pixel; none, or through that view's horizon:
            # the mask is taken in image coordinates
            to_past = None if past_view is None else np.linalg.solve(past_view, view)
            spread = math.inf if to_past is None else stretch(to_past, w, h)
            if not math.isfinite(spread):
                out |= past > 0
                continue
            r = int(spread // 2)  # a current pixel spans this many earlier ones each side
            if r > 0:
                past = cv2.dilate(past, np.ones((2 * r + 1, 2 * r + 1), np.uint8))
            warped = cv2.warpPerspective(
                past * np.uint8(255),
                to_past,
                (w, h),
                flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                borderMode=cv2.BORDER_CONSTANT,
                borderValue=0,
            )
            out |= warped > 0  # any of the four pixels round the sample point
        return out


def stretch(h: np.ndarray, w: int, hgt: int) -> float:
    """The most earlier-frame pixels one current pixel spans along any direction, over the frame's
    corners and centre: the largest singular value of the homography's Jacobian there; infinite
    when part of the frame maps through the line at infinity (behind that view's horizon)."""
    if (h @ np.array([w / 2.0, hgt / 2.0, 1.0]))[2] < 0:
        h = -h  # a homography's overall sign is arbitrary
    worst = 0.0
    for x, y in ((0.0, 0.0), (w - 1.0, 0.0), (0.0, hgt - 1.0), (w - 1.0, hgt - 1.0), (w / 2.0, hgt / 2.0)):
        p = h @ np.array([x, y, 1.0])
        if not p[2] > 0:
            return math.inf
        jac = (h[:2, :2] * p[2] - np.outer(p[:2], h[2, :2])) / p[2] ** 2
        worst = max(worst, float(np.linalg.norm(jac, 2)))
    return worst


def _usable(view: np.ndarray | None) -> np.ndarray | None:
    """`view` as a float64 3x3 when it is finite and invertible, else None (taken unregistered)."""
    if view is None:
        return None
    v = np.asarray(view, dtype=np.float64)
    if v.shape != (3, 3) or not np.all(np.isfinite(v)):
        return None
    det = float(np.linalg.det(v))
    return v if np.isfinite(det) and abs(det) > 1e-12 * float(np.abs(v).max()) ** 3 else None
