"""E2: temporal history that keeps temporally sparse unsafe classifications.

A pixel is unsafe in the E2 output when it was unsafe in any of the last N masks pushed
(the current one included; N = 1 is no history). "Frames" are the frames actually processed: a
live service that drops camera frames counts only the ones it ran. Implemented with a per-pixel
count of unsafe frames in the window, so a push costs the same for any N.
"""

from __future__ import annotations

from collections import deque

import numpy as np


class TemporalHistory:
    """The union of the last `n` unsafe masks; reset on `reset()` or when the mask shape changes."""

    def __init__(self, n: int = 5) -> None:
        if n < 1:
            raise ValueError(f"E2 history {n} must be >= 1")
        self.n = n
        self._window: deque[np.ndarray] = deque()
        self._count: np.ndarray | None = None

    def reset(self) -> None:
        self._window.clear()
        self._count = None

    def __len__(self) -> int:
        return len(self._window)

    def push(self, unsafe: np.ndarray) -> np.ndarray:
        """Add this frame's unsafe mask; return the union over the window (bool, new array)."""
        if self._count is not None and self._count.shape != unsafe.shape:
            self.reset()
        if self._count is None:
            self._count = np.zeros(unsafe.shape, dtype=np.uint16)
        current = unsafe.astype(np.uint8)
        self._window.append(current)
        self._count += current
        if len(self._window) > self.n:
            self._count -= self._window.popleft()
        return self._count > 0
