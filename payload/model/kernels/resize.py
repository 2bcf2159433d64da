"""RESIZE_BILINEAR (int8 integer kernel, uint8 float kernel) and RESIZE_NEAREST_NEIGHBOR (spec §3.15–3.16)."""

from __future__ import annotations

import numpy as np


def _c_div(a: np.ndarray, b: int) -> np.ndarray:
    """C integer division (truncates toward zero)."""
    return np.where(a >= 0, a // b, -((-a) // b))


def bilinear_coords_int(in_size: int, out_size: int, align_corners: bool, half_pixel: bool):
    """10-bit fixed-point source coordinates of the int8 kernel: (v, lo, hi) int64 [out]."""
    if align_corners and out_size > 1:
        sc = ((1 << 10) * (in_size - 1) + (out_size - 1) // 2) // (out_size - 1)
    else:
        sc = ((1 << 10) * in_size + out_size // 2) // out_size
    i = np.arange(out_size, dtype=np.int64)
    v = i * sc + sc // 2 - (1 << 9) if half_pixel else i * sc
    lo = np.maximum(_c_div(v, 1 << 10), 0)
    hi = np.minimum(_c_div(v + (1 << 10) - 1, 1 << 10), in_size - 1)
    return v, lo, hi


def resize_bilinear_int8(x: np.ndarray, ys, xs) -> np.ndarray:
    """All-integer bilinear: 20-bit weighted sum in int64, then trunc((o + sgn(o)*2^19) / 2^20)."""
    vy, y0, y1 = ys
    vx, x0, x1 = xs
    wy1 = (vy - (y0 << 10))[None, :, None, None]
    wy0 = (1 << 10) - wy1
    wx1 = (vx - (x0 << 10))[None, None, :, None]
    wx0 = (1 << 10) - wx1
    q = x.astype(np.int64)
    r0, r1 = q[:, y0], q[:, y1]
    o = (
        r0[:, :, x0] * wy0 * wx0
        + r1[:, :, x0] * wy1 * wx0
        + r0[:, :, x1] * wy0 * wx1
        + r1[:, :, x1] * wy1 * wx1
    )
    rnd = np.where(o > 0, 1 << 19, -(1 << 19))
    return _c_div(o + rnd, 1 << 20).astype(x.dtype)


def bilinear_coords_float(in_size: int, out_size: int, align_corners: bool, half_pixel: bool):
    """float32 source coordinates of the generic kernel: (v, lo, hi)."""
    if align_corners and out_size > 1:
        scale = np.float32(in_size - 1) / np.float32(out_size - 1)
    else:
        scale = np.float32(in_size) / np.float32(out_size)
    i = np.arange(out_size, dtype=np.float32)
    v = ((i + np.float32(0.5)) * scale - np.float32(0.5)) if half_pixel else i * scale
    v = v.astype(np.float32)
    lo = np.maximum(np.floor(v).astype(np.int64), 0)
    hi = np.minimum(np.ceil(v).astype(np.int64), in_size - 1)
    return v, lo, hi


def resize_bilinear_float(x: np.ndarray, ys, xs) -> np.ndarray:
    """Generic (uint8) bilinear in float32, in the reference's left-to-right order, +0.5, truncated."""
    vy, y0, y1 = ys
    vx, x0, x1 = xs
    one = np.float32(1)
    dy = (vy - y0.astype(np.float32)).astype(np.float32)[None, :, None, None]
    dx = (vx - x0.astype(np.float32)).astype(np.float32)[None, None, :, None]
    q = x.astype(np.float32)
    r0, r1 = q[:, y0], q[:, y1]
    a = r0[:, :, x0] * (one - dy) * (one - dx)
    a = a + r1[:, :, x0] * dy * (one - dx)
    a = a + r0[:, :, x1] * (one - dy) * dx
    a = a + r1[:, :, x1] * dy * dx
    a = a + np.float32(0.5)
    return a.astype(x.dtype)


def nearest_coords(in_size: int, out_size: int, align_corners: bool, half_pixel: bool) -> np.ndarray:
    """Source index per output index (float32 scale; floor, or round with align_corners)."""
    if align_corners and out_size > 1:
        scale = np.float32(in_size - 1) / np.float32(out_size - 1)
    else:
        scale = np.float32(in_size) / np.float32(out_size)
    off = np.float32(0.5 if half_pixel else 0.0)
    v = ((np.arange(out_size, dtype=np.float32) + off) * scale).astype(np.float32)
    if align_corners:
        t = np.trunc(v)
        src = (t + (v - t >= 0.5)).astype(np.int64)
    else:
        src = np.floor(v).astype(np.int64)
    src = np.minimum(src, in_size - 1)
    if half_pixel:
        src = np.maximum(src, 0)
    return src


def resize_nearest(x: np.ndarray, ys: np.ndarray, xs: np.ndarray) -> np.ndarray:
    """Plain gather; quantization is unchanged."""
    return x[:, ys][:, :, xs]
