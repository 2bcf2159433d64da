"""SOFTMAX, 8-bit reference: gemmlowp fixed-point exp and Newton reciprocal (spec §3.14).

Vectorised over rows (the last axis is reduced); every value is held in int64 and the int32
semantics (SRDHM, RDBPOT, saturating shifts, uint32 wrap) are applied explicitly.
"""

from __future__ import annotations

import math

import numpy as np

from payload.model.kernels.quant import INT32_MAX, INT32_MIN, QRANGE, quantize_multiplier, rdbpot, srdhm

SCALED_DIFF_INTEGER_BITS = 5
ACCUM_INTEGER_BITS = 12
_EXP_BARREL = (
    (24, 1672461947),
    (25, 1302514674),
    (26, 790015084),
    (27, 290630308),
    (28, 39332535),
    (29, 720401),
    (30, 242),
)


def softmax_params(beta: float, s_in: float) -> tuple[int, int, int]:
    """(M_beta, L_beta, diff_min) computed in double as in the reference Prepare."""
    real = min(float(beta) * float(s_in) * float(1 << (31 - SCALED_DIFF_INTEGER_BITS)), float(2**31 - 1))
    m, s = quantize_multiplier(real)
    max_input_rescaled = (
        ((1 << SCALED_DIFF_INTEGER_BITS) - 1) * (1 << (31 - SCALED_DIFF_INTEGER_BITS)) / (1 << s)
    )
    diff_min = -math.floor(max_input_rescaled)
    return m, s, diff_min


def sat_shl(v: np.ndarray, k: int) -> np.ndarray:
    """Saturating left shift of int32 values by k."""
    lim = (1 << (31 - k)) - 1
    return np.where(v > lim, INT32_MAX, np.where(v < -lim, INT32_MIN, v << k))


def exp_on_interval(a: np.ndarray) -> np.ndarray:
    """exp(x) for x in [-1/4, 0) in Q0.31 (Taylor around -1/8)."""
    c = 1895147668
    x = a + (1 << 28)
    x2 = srdhm(x, x)
    x3 = srdhm(x2, x)
    x4 = srdhm(x2, x2)
    x4_over_4 = rdbpot(x4, 2)
    p = rdbpot(srdhm(x4_over_4 + x3, 715827883) + x2, 1)
    return c + srdhm(c, x + p)


def exp_negative(a: np.ndarray) -> np.ndarray:
    """exp(a) for a <= 0 in Q5.26, result Q0.31."""
    quarter = 1 << 24
    m = (a & (quarter - 1)) - quarter
    y = exp_on_interval(sat_shl(m, SCALED_DIFF_INTEGER_BITS))
    rem = m - a
    for bit, c in _EXP_BARREL:
        y = np.where((rem >> bit) & 1 != 0, srdhm(y, c), y)
    return np.where(a == 0, INT32_MAX, y)


def _rounding_half_sum(a: np.ndarray, b: int) -> np.ndarray:
    """gemmlowp RoundingHalfSum on int32: (a + b + sign) / 2, with C truncating division."""
    s = a + b
    s = s + np.where(s >= 0, 1, -1)
    return np.where(s >= 0, s // 2, -((-s) // 2))


def _one_over_one_plus_x(a: np.ndarray) -> np.ndarray:
    hd = _rounding_half_sum(a, INT32_MAX)
    x = 1515870810 + srdhm(hd, -1010580540)
    for _ in range(3):
        x = x + sat_shl(srdhm(x, (1 << 29) - srdhm(hd, x)), 2)
    return sat_shl(x, 1)


def softmax(x: np.ndarray, *, m_beta: int, l_beta: int, diff_min: int, out_dtype: np.dtype) -> np.ndarray:
    """Reference 8-bit softmax over the last axis; output scale 1/256 (zp -128 for int8, 0 for uint8)."""
    qmin, qmax = QRANGE[np.dtype(out_dtype)]
    v = x.astype(np.int64)
    d = v - v.max(axis=-1, keepdims=True)
    valid = d >= diff_min
    r = srdhm(np.where(valid, d, 0) << l_beta, m_beta)
    e = np.where(valid, exp_negative(r), 0)
    total = np.sum(rdbpot(e, ACCUM_INTEGER_BITS), axis=-1, keepdims=True)
    total = ((total + 2**31) & 0xFFFFFFFF) - 2**31  # int32 add wraps
    h = _clz32(total)
    nb = ACCUM_INTEGER_BITS - h
    shifted = ((total & 0xFFFFFFFF) << h) & 0xFFFFFFFF
    t = shifted - 2**31  # uint32 wrap then reinterpret as int32
    s = _one_over_one_plus_x(t)
    exponent = nb + 31 - 8
    out = rdbpot(srdhm(s, e), exponent) + qmin
    out = np.where(valid, out, qmin)
    return np.clip(out, qmin, qmax).astype(out_dtype)


def _clz32(v: np.ndarray) -> np.ndarray:
    """Count leading zeros of the uint32 reading of nonzero int32 values (exact, via bit tests)."""
    x = np.asarray(v, dtype=np.int64) & 0xFFFFFFFF
    bits = np.zeros_like(x)
    for shift in (16, 8, 4, 2, 1):
        big = x >= (np.int64(1) << shift)
        bits = bits + np.where(big, shift, 0)
        x = np.where(big, x >> shift, x)
    return 31 - bits
