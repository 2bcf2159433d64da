"""Bilinear sampling of images at continuous pixel coordinates (pixel centres at integers), with the
edges clamped (an orthophoto under survey points) or wrapped (a tiling texture on the ground)."""

from __future__ import annotations

import numpy as np


def bilinear(image: np.ndarray, col: np.ndarray, row: np.ndarray, *, wrap: bool = False) -> np.ndarray:
    """Samples of an (H, W) or (H, W, C) image at (col, row): shape (N,) or (N, C), float32.

    wrap=False clamps to the edge pixels; wrap=True treats the image as one tile of a periodic plane.
    """
    h, w = image.shape[:2]
    if wrap:
        c0f, r0f = np.floor(col), np.floor(row)
        fc, fr = col - c0f, row - r0f
        c0, r0 = c0f.astype(np.int64) % w, r0f.astype(np.int64) % h
        c1, r1 = (c0 + 1) % w, (r0 + 1) % h
    else:
        c, r = np.clip(col, 0.0, w - 1.0), np.clip(row, 0.0, h - 1.0)
        c0 = np.minimum(np.floor(c).astype(np.int64), max(w - 2, 0))
        r0 = np.minimum(np.floor(r).astype(np.int64), max(h - 2, 0))
        c1, r1 = np.minimum(c0 + 1, w - 1), np.minimum(r0 + 1, h - 1)
        fc, fr = c - c0, r - r0
    fc, fr = fc.astype(np.float32), fr.astype(np.float32)
    if image.ndim == 3:
        fc, fr = fc[:, None], fr[:, None]
    top = image[r0, c0] * (1 - fc) + image[r0, c1] * fc
    bottom = image[r1, c0] * (1 - fc) + image[r1, c1] * fc
    return (top * (1 - fr) + bottom * fr).astype(np.float32)
