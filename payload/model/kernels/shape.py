"""RESHAPE and PAD (spec §3.17)."""

from __future__ import annotations

import numpy as np


def reshape(x: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """A copy-free reshape to the output tensor's static shape."""
    return x.reshape(shape)


def pad(x: np.ndarray, paddings: np.ndarray, fill: int) -> np.ndarray:
    """Pad with the output zero point (`paddings` is [rank, 2] of before/after counts)."""
    return np.pad(x, [(int(a), int(b)) for a, b in paddings], mode="constant", constant_values=fill)
