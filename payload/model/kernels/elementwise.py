"""ADD, MUL, CONCATENATION, QUANTIZE, DEQUANTIZE (spec §3.9–3.13)."""

from __future__ import annotations

import numpy as np

from payload.model.kernels.quant import QRANGE, mbqm, round_half_away, wrap32

ADD_LEFT_SHIFT = 20


def add(
    x1: np.ndarray,
    x2: np.ndarray,
    *,
    zp1: int,
    zp2: int,
    m1: tuple[int, int],
    m2: tuple[int, int],
    mo: tuple[int, int],
    zp_out: int,
    lo: int,
    hi: int,
    dtype: np.dtype,
) -> np.ndarray:
    """8-bit ADD: both inputs scaled by 2^20, rescaled to a common scale, summed, rescaled (§3.10)."""
    a = mbqm((x1.astype(np.int64) - zp1) << ADD_LEFT_SHIFT, *m1)
    b = mbqm((x2.astype(np.int64) - zp2) << ADD_LEFT_SHIFT, *m2)
    y = mbqm(a + b, *mo) + zp_out
    return np.clip(y, lo, hi).astype(dtype)


def mul(
    x1: np.ndarray,
    x2: np.ndarray,
    *,
    zp1: int,
    zp2: int,
    m: tuple[int, int],
    zp_out: int,
    lo: int,
    hi: int,
    dtype: np.dtype,
) -> np.ndarray:
    """8-bit MUL: zp_out + MBQM(wrap32((x1 - zp1)(x2 - zp2)), M, s), clamped (§3.11)."""
    p = wrap32((x1.astype(np.int64) - zp1) * (x2.astype(np.int64) - zp2))
    y = mbqm(p, *m) + zp_out
    return np.clip(y, lo, hi).astype(dtype)


def requantize_f32(q: np.ndarray, k: np.float32, b: np.float32, zp_out: int, dtype: np.dtype) -> np.ndarray:
    """uint8 concat input rescale in float32: clamp(round_half_away(q*k + b) + zp_out)."""
    v = q.astype(np.float32) * k + b
    lo, hi = QRANGE[np.dtype(dtype)]
    return np.clip(round_half_away(v).astype(np.int64) + zp_out, lo, hi).astype(dtype)


def concatenation(parts: list[np.ndarray], axis: int) -> np.ndarray:
    """Plain concatenation (inputs already share the output's quantization)."""
    return np.concatenate(parts, axis=axis)


def quantize_float(x: np.ndarray, scale: float, zp: int, dtype: np.dtype) -> np.ndarray:
    """float32 -> 8-bit: clamp(round_half_away(x / float32(scale)) + zp), division in float32."""
    v = np.asarray(x, dtype=np.float32) / np.float32(scale)
    lo, hi = QRANGE[np.dtype(dtype)]
    r = round_half_away(v).astype(np.float64)
    return np.clip(r + zp, lo, hi).astype(dtype)


def requantize(x: np.ndarray, *, zp_in: int, zp_out: int, m: tuple[int, int], dtype: np.dtype) -> np.ndarray:
    """8-bit -> 8-bit QUANTIZE: clamp(MBQM(q - zp_in, M, s) + zp_out)."""
    y = mbqm(x.astype(np.int64) - zp_in, *m) + zp_out
    lo, hi = QRANGE[np.dtype(dtype)]
    return np.clip(y, lo, hi).astype(dtype)


def flip_sign_bit(x: np.ndarray, dtype: np.dtype) -> np.ndarray:
    """uint8 <-> int8 with equal scales and zero points 128 apart: q ^ 0x80."""
    return (x.view(np.uint8) ^ np.uint8(0x80)).view(dtype)


def dequantize(x: np.ndarray, scale: float, zp: int) -> np.ndarray:
    """float32(double(scale) * (q - zp))."""
    return (np.float64(scale) * (x.astype(np.float64) - zp)).astype(np.float32)
