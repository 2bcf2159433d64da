"""MAX_POOL_2D and AVERAGE_POOL_2D (spec §3.8): padding taps are skipped (max) or not counted (avg)."""

from __future__ import annotations

import numpy as np

from payload.model.kernels.quant import QRANGE


def _taps(xp: np.ndarray, kernel: tuple[int, int], stride: tuple[int, int], out_hw: tuple[int, int]):
    kh, kw = kernel
    sh, sw = stride
    oh, ow = out_hw
    for ky in range(kh):
        for kx in range(kw):
            yield xp[:, ky : ky + (oh - 1) * sh + 1 : sh, kx : kx + (ow - 1) * sw + 1 : sw]


def _pad(x: np.ndarray, pad: tuple[int, int], kernel, stride, out_hw, fill, dtype) -> np.ndarray:
    n, h, w, c = x.shape
    hp = (out_hw[0] - 1) * stride[0] + kernel[0]
    wp = (out_hw[1] - 1) * stride[1] + kernel[1]
    xp = np.full((n, max(hp, pad[0] + h), max(wp, pad[1] + w), c), fill, dtype=dtype)
    xp[:, pad[0] : pad[0] + h, pad[1] : pad[1] + w] = x
    return xp


def max_pool2d(x, *, kernel, stride, pad, out_hw, lo: int, hi: int) -> np.ndarray:
    """Max over in-image taps (padding filled with the dtype minimum, which never wins), then clamp."""
    qmin, _ = QRANGE[x.dtype]
    xp = _pad(x, pad, kernel, stride, out_hw, qmin, x.dtype)
    out = None
    for tap in _taps(xp, kernel, stride, out_hw):
        out = tap.copy() if out is None else np.maximum(out, tap, out=out)
    return np.clip(out, lo, hi).astype(x.dtype)


def _axis_counts(size: int, k: int, stride: int, pad: int, out: int) -> np.ndarray:
    start = np.arange(out, dtype=np.int64) * stride - pad
    return np.clip(np.minimum(start + k, size) - np.maximum(start, 0), 0, None)


def pool_counts(in_hw, *, kernel, stride, pad, out_hw) -> np.ndarray:
    """Number of in-image taps per output position, int64 [OH, OW, 1] (separable in y and x)."""
    ch = _axis_counts(in_hw[0], kernel[0], stride[0], pad[0], out_hw[0])
    cw = _axis_counts(in_hw[1], kernel[1], stride[1], pad[1], out_hw[1])
    return (ch[:, None] * cw[None, :])[:, :, None]


def avg_pool2d(x, *, kernel, stride, pad, out_hw, counts: np.ndarray, lo: int, hi: int) -> np.ndarray:
    """Rounded average over in-image taps: (sum +- n/2) / n with C truncating division, then clamp."""
    xp = _pad(x.astype(np.int64), pad, kernel, stride, out_hw, 0, np.int64)
    total = sum(_taps(xp, kernel, stride, out_hw))
    half = counts // 2
    num = np.where(total > 0, total + half, total - half)
    q = np.sign(num) * (np.abs(num) // counts)  # C division truncates toward zero
    return np.clip(q, lo, hi).astype(x.dtype)
