"""Fixed-point primitives of TFLite's reference kernels (spec §1), vectorised over int64 arrays.

Values are held in int64 and reduced to int32 explicitly where C++ would wrap. All functions are
pure: they return new arrays and never modify their arguments.
"""

from __future__ import annotations

import math

import numpy as np

INT32_MIN = -(2**31)
INT32_MAX = 2**31 - 1

QRANGE = {np.dtype(np.int8): (-128, 127), np.dtype(np.uint8): (0, 255)}


def wrap32(x: np.ndarray) -> np.ndarray:
    """Two's-complement reduction of int64 values to the int32 range (what C++ int32 arithmetic does)."""
    return ((np.asarray(x, dtype=np.int64) + 2**31) & 0xFFFFFFFF) - 2**31


def srdhm(a: np.ndarray, b: np.ndarray | int) -> np.ndarray:
    """SaturatingRoundingDoublingHighMul (§1.1): round-half-up of a*b / 2^31, saturating MIN*MIN."""
    a = np.asarray(a, dtype=np.int64)
    b = np.asarray(b, dtype=np.int64)
    out = (a * b + 2**30) >> 31
    sat = (a == INT32_MIN) & (b == INT32_MIN)
    if np.any(sat):
        out = np.where(sat, INT32_MAX, out)
    return out


def rdbpot(x: np.ndarray, e: np.ndarray | int) -> np.ndarray:
    """RoundingDivideByPOT (§1.2): x / 2^e rounded to nearest, ties away from zero; 0 <= e <= 31."""
    x = np.asarray(x, dtype=np.int64)
    e = np.asarray(e, dtype=np.int64)
    mask = (np.int64(1) << e) - 1
    thr = (mask >> 1) + (x < 0)
    return (x >> e) + ((x & mask) > thr)


def mbqm(x: np.ndarray, m: np.ndarray | int, s: np.ndarray | int) -> np.ndarray:
    """MultiplyByQuantizedMultiplier, double rounding (§1.3): RDBPOT(SRDHM(wrap32(x*2^L), M), R)."""
    s = np.asarray(s, dtype=np.int64)
    left = np.maximum(s, 0)
    right = np.maximum(-s, 0)
    x = np.asarray(x, dtype=np.int64)
    if np.any(left):
        x = wrap32(x << left)
    return rdbpot(srdhm(x, m), right)


def mbqm_fast(acc: np.ndarray, m: np.ndarray, s: np.ndarray) -> np.ndarray:
    """`mbqm` for int32-ranged `acc` and multipliers M > INT32_MIN, in place on a fresh int64 array.

    The hot path of every conv-like op: SRDHM cannot saturate (M != INT32_MIN), and the tie rule of
    RDBPOT is folded into one add: (h + 2^(R-1) - [h<0 and R>0]) >> R.
    """
    s = np.asarray(s, dtype=np.int64)
    left = np.maximum(s, 0)
    right = np.maximum(-s, 0)
    h = np.array(acc, dtype=np.int64, copy=True)
    if np.any(left):
        h <<= left
        h = wrap32(h)
    h *= np.asarray(m, dtype=np.int64)
    h += 2**30
    h >>= 31
    neg = h < 0
    if np.any(right == 0):
        neg &= right > 0
    h += np.where(right > 0, np.int64(1) << np.maximum(right - 1, 0), 0)
    h -= neg
    h >>= right
    return h


def quantize_multiplier(d: float) -> tuple[int, int]:
    """QuantizeMultiplier (§1.6): real d ~= M * 2^(s-31) with M in [2^30, 2^31); negative d allowed."""
    d = float(d)
    if not math.isfinite(d):
        raise ValueError(f"real multiplier {d} is not finite")
    if d == 0.0:
        return 0, 0
    q, s = math.frexp(d)
    v = q * 2**31
    mq = math.floor(v + 0.5) if v >= 0 else -math.floor(-v + 0.5)
    if mq == 2**31:
        mq = 2**30
        s += 1
    if s < -31:
        return 0, 0
    return int(mq), int(s)


def quantize_multipliers(reals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`quantize_multiplier` over an array of reals: (M int64[n], s int64[n])."""
    pairs = [quantize_multiplier(float(r)) for r in np.asarray(reals, dtype=np.float64).ravel()]
    return np.array([p[0] for p in pairs], dtype=np.int64), np.array([p[1] for p in pairs], dtype=np.int64)


def round_half_away(x: np.ndarray) -> np.ndarray:
    """C `round`: nearest integer, halves away from zero, exactly (no x+0.5 double rounding)."""
    x = np.asarray(x)
    t = np.trunc(x)
    frac = x - t
    return t + np.where(frac >= 0.5, 1, 0) - np.where(frac <= -0.5, 1, 0)


def f32(x: float) -> float:
    """Round a Python float to float32 (C++ `float` arithmetic)."""
    return float(np.float32(x))


def quantize_f32(value: float, scale: float, zero_point: int) -> int:
    """`zp + round_half_away_f32(value / scale)` with the division in float32 (the activation-range rule)."""
    q = np.float32(value) / np.float32(scale)
    return int(zero_point) + int(round_half_away(np.float32(q)))


def activation_range(activation: str, scale: float, zero_point: int, dtype: np.dtype) -> tuple[int, int]:
    """Clamp range [lo, hi] of a fused activation on an output tensor (§2)."""
    qmin, qmax = QRANGE[np.dtype(dtype)]
    if activation == "NONE":
        return qmin, qmax
    if activation == "RELU":
        return max(qmin, quantize_f32(0.0, scale, zero_point)), qmax
    if activation == "RELU6":
        return max(qmin, quantize_f32(0.0, scale, zero_point)), min(
            qmax, quantize_f32(6.0, scale, zero_point)
        )
    if activation == "RELU_N1_TO_1":
        return max(qmin, quantize_f32(-1.0, scale, zero_point)), min(
            qmax, quantize_f32(1.0, scale, zero_point)
        )
    raise ValueError(f"unsupported fused activation {activation}")


def single_rounding_mbqm(x: np.ndarray, m: np.ndarray | int, s: np.ndarray | int) -> np.ndarray:
    """The TFLITE_SINGLE_ROUNDING variant (§1.4); not used by the oracle, kept to prove tests can fail."""
    x = np.asarray(x, dtype=np.int64)
    t = 31 - np.asarray(s, dtype=np.int64)
    # x*M fits in int64 (|x| < 2^31, |M| < 2^31), and 2^(T-1) <= 2^61.
    return (x * np.asarray(m, dtype=np.int64) + (np.int64(1) << (t - 1))) >> t
