"""CONV_2D, DEPTHWISE_CONV_2D, TRANSPOSE_CONV and FULLY_CONNECTED (spec §3.1–3.4), exact via float BLAS.

Exactness argument (why float GEMM gives the int32 accumulator bit for bit): the accumulator is a sum of
integer products. A float format with a p-bit significand represents every integer of magnitude <= 2^p
exactly, and every partial sum BLAS forms (in any order, with or without FMA) is a sum of a subset of
the products, so its magnitude is at most B = max|x - c| * max_o sum_k |w'[o, k]|. If B <= 2^24 every
intermediate of a float32 GEMM is an exactly represented integer, hence the result is exact; otherwise
float64 (p = 53) is used, which holds for any 8-bit conv with fewer than 2^37 taps. B is computed once
per layer from the actual weights (`accumulator_dtype`).

Centering: the conv input is fed as (x - c) with c = 0 for int8 and c = 128 for uint8, so |x - c| <= 128,
padding taps carry (zp_in - c), and the constant (c - zp_in) * sum(w') is folded into the bias.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.lib.stride_tricks import as_strided

from payload.model.kernels.quant import INT32_MIN, mbqm_fast, round_half_away

FLOAT32_EXACT = 2**24
BLOCK_ELEMENTS = 1 << 21  # im2col block size (floats): bounds the temporary to ~8 MB in float32
ACC_BLOCK = 1 << 16  # accumulator block (outputs): keeps the int64 requantization passes in cache


def center_of(dtype: np.dtype) -> int:
    """The value subtracted from raw inputs before the GEMM: keeps |x - c| <= 128."""
    return 128 if np.dtype(dtype) == np.uint8 else 0


def accumulator_dtype(max_abs_x: int, w_abs_sum: np.ndarray) -> np.dtype:
    """float32 if every partial sum of the GEMM stays within 2^24 (exact), else float64."""
    bound = int(max_abs_x) * int(np.max(w_abs_sum, initial=0))
    return np.dtype(np.float32) if bound <= FLOAT32_EXACT else np.dtype(np.float64)


def out_size(size: int, k: int, stride: int, dilation: int, padding: str) -> int:
    """Output size per §2 (SAME: ceil(in/stride); VALID: floor((in - eff)/stride) + 1)."""
    eff = (k - 1) * dilation + 1
    if padding == "SAME":
        return (size + stride - 1) // stride
    return (size - eff) // stride + 1


def pad_before(size: int, k: int, stride: int, dilation: int, out: int) -> int:
    """Leading padding: floor(total / 2) with total = max(0, (out - 1)*stride + eff - in)."""
    eff = (k - 1) * dilation + 1
    return max(0, (out - 1) * stride + eff - size) // 2


@dataclass(frozen=True)
class Requant:
    """Per-channel requantization of an int32-ranged accumulator to the output dtype (fixed-point MBQM)."""

    multiplier: np.ndarray  # int64 [O] (or [1])
    shift: np.ndarray  # int64 [O]
    zero_point: int
    lo: int
    hi: int
    dtype: np.dtype
    _cache: dict = field(default_factory=dict, compare=False, repr=False)

    def __call__(self, acc: np.ndarray) -> np.ndarray:
        h = mbqm_fast(acc, self.multiplier, self.shift)
        h += self.zero_point
        np.clip(h, self.lo, self.hi, out=h)
        return h.astype(self.dtype)

    def with_bias(self, acc: np.ndarray, bias: np.ndarray) -> np.ndarray:
        """requant(acc + bias) for `acc` [N, O] holding exact integers, in as few int64 passes as possible.

        Same arithmetic as `mbqm_fast` when every shift is <= 0 (multiplier < 1, the conv case):
        the bias and the SRDHM nudge are folded into one add, bias*M + 2^30 (|acc + bias| < 2^31 and
        M < 2^31 keep every term below 2^63); the zero point is added after the clamp, in the output
        type. The per-channel constants are tiled to the block's flat length, so every pass is a
        long 1-D loop instead of a broadcast over rows of O elements.
        """
        if np.any(self.shift > 0) or np.any(self.multiplier == INT32_MIN):
            a = acc.astype(np.int64)
            a += bias
            return self(a)
        m, nudge, half, right = self._tiled(acc.size, bias)
        h = acc.reshape(-1).astype(np.int64)
        h *= m
        h += nudge
        h >>= 31
        neg = h >> 63  # -1 where negative: ties then round away from zero
        if np.any(self.shift == 0):
            neg &= -(right > 0).astype(np.int64)
        h += neg
        h += half
        h >>= right
        np.clip(h, self.lo - self.zero_point, self.hi - self.zero_point, out=h)
        out = h.astype(self.dtype)
        if self.zero_point:
            out += np.asarray(self.zero_point).astype(self.dtype)
        return out.reshape(acc.shape)

    def _tiled(self, size: int, bias: np.ndarray):
        """(M, bias*M + 2^30, 2^(R-1), R) tiled to `size` elements; cached per (size, bias)."""
        key = (size, bias.tobytes())
        hit = self._cache.get(key)
        if hit is None:
            o = self.multiplier.size if self.multiplier.size > 1 else bias.size
            reps = size // max(o, 1)
            right = np.broadcast_to(-self.shift, (o,)).astype(np.int64)
            m = np.broadcast_to(self.multiplier, (o,)).astype(np.int64)
            half = np.where(right > 0, np.int64(1) << np.maximum(right - 1, 0), 0)
            nudge = np.broadcast_to(bias, (o,)).astype(np.int64) * m + (1 << 30)
            hit = tuple(np.tile(a, reps) for a in (m, nudge, half, right))
            if len(self._cache) > 8:
                self._cache.clear()
            self._cache[key] = hit
        return hit


@dataclass(frozen=True)
class DoubleRequant:
    """FULLY_CONNECTED int8 per-channel reference requantization in double (§3.4)."""

    multiplier: np.ndarray  # float64 [O]
    zero_point: int
    lo: int
    hi: int
    dtype: np.dtype

    def __call__(self, acc: np.ndarray) -> np.ndarray:
        y = round_half_away(acc.astype(np.float64) * self.multiplier) + self.zero_point
        return np.clip(y, self.lo, self.hi).astype(self.dtype)


def _padded(
    x: np.ndarray, c: int, fill: int, top: int, left: int, hp: int, wp: int, dtype: np.dtype
) -> np.ndarray:
    """(x - c) as `dtype`, placed at (top, left) in an [N, hp, wp, C] array filled with `fill` - c."""
    n, h, w, ch = x.shape
    out = np.full((n, hp, wp, ch), fill - c, dtype=dtype)
    hh, ww = max(0, min(h, hp - top)), max(0, min(w, wp - left))
    np.subtract(x[:, :hh, :ww], c, out=out[:, top : top + hh, left : left + ww], dtype=dtype)
    return out


def strip_width(out_channels: int, kw: int, ow: int) -> int:
    """How many horizontally adjacent outputs one GEMM row computes (see `banded_weights`).

    BLAS is inefficient for GEMMs with few output columns (U-Nets have 8 at full resolution);
    computing r neighbours per row makes N = r*O ~ 32 and halves the im2col traffic.
    """
    if out_channels >= 32 or kw == 1:
        return 1
    return max(1, min(32 // out_channels, ow))


def banded_weights(wq: np.ndarray, r: int, stride_w: int, dilation_w: int, dtype: np.dtype) -> np.ndarray:
    """(w - zp_w) [O, KH, KW, C] as a [KH*span*C, r*O] matrix computing r adjacent outputs at once.

    span = (r-1)*sw + (KW-1)*dw + 1 input columns; output j of the strip uses columns j*sw + kx*dw.
    The extra entries are zeros, so every column still sums exactly the conv's own products.
    """
    o, kh, kw, c = wq.shape
    span = (r - 1) * stride_w + (kw - 1) * dilation_w + 1
    wb = np.zeros((kh, span, c, r, o), dtype=dtype)
    for j in range(r):
        for kx in range(kw):
            wb[:, j * stride_w + kx * dilation_w, :, j, :] = wq[:, :, kx, :].transpose(1, 2, 0)
    return wb.reshape(kh * span * c, r * o)


def conv2d(
    x: np.ndarray,
    w_cols: np.ndarray,
    bias: np.ndarray,
    *,
    kernel: tuple[int, int],
    stride: tuple[int, int],
    dilation: tuple[int, int],
    out_hw: tuple[int, int],
    pad: tuple[int, int],
    zp_in: int,
    center: int,
    requant: Requant,
    strip: int = 1,
) -> np.ndarray:
    """CONV_2D on NHWC x; `w_cols` = `banded_weights(w - zp_w, strip, ...)` as float; folded int64 bias.

    Row-blocked im2col: each block of output rows is gathered through a strided view into a
    [rows*OW/strip, K] matrix and multiplied with the weights in one GEMM.
    """
    n, _, _, ch = x.shape
    kh, kw = kernel
    sh, sw = stride
    dh, dw = dilation
    oh, ow = out_hw
    r = strip
    owr = -(-ow // r) * r
    span = (r - 1) * sw + (kw - 1) * dw + 1
    hp = (oh - 1) * sh + (kh - 1) * dh + 1
    wp = (owr - 1) * sw + (kw - 1) * dw + 1
    xp = _padded(x, center, zp_in, pad[0], pad[1], hp, wp, w_cols.dtype)
    k = w_cols.shape[0]
    o = w_cols.shape[1] // r
    out = np.empty((n, oh, ow, o), dtype=requant.dtype)
    rows = max(1, min(oh, BLOCK_ELEMENTS // max(1, owr * k // r), ACC_BLOCK // max(1, owr * o)))
    simple = kh == 1 and kw == 1 and sh == 1 and sw == 1 and r == 1
    for b in range(n):
        xb = xp[b]
        s0, s1, s2 = xb.strides
        view = as_strided(
            xb, shape=(oh, owr // r, kh, span, ch), strides=(s0 * sh, s1 * sw * r, s0 * dh, s1, s2)
        )
        for r0 in range(0, oh, rows):
            r1 = min(oh, r0 + rows)
            cols = xb[r0:r1].reshape(-1, ch) if simple else view[r0:r1].reshape(-1, k)
            acc = (cols @ w_cols).reshape(r1 - r0, owr, o)
            if owr != ow:
                acc = acc[:, :ow]
            out[b, r0:r1] = requant.with_bias(acc.reshape(-1, o), bias).reshape(r1 - r0, ow, o)
    return out


def depthwise_conv2d(
    x: np.ndarray,
    w_taps: np.ndarray,
    bias: np.ndarray,
    *,
    kernel: tuple[int, int],
    stride: tuple[int, int],
    dilation: tuple[int, int],
    out_hw: tuple[int, int],
    pad: tuple[int, int],
    zp_in: int,
    depth_multiplier: int,
    requant: Requant,
) -> np.ndarray:
    """DEPTHWISE_CONV_2D with `w_taps` = (w - zp_w) as int32 [KH, KW, C*M]; int32 accumulation (as C++)."""
    kh, kw = kernel
    sh, sw = stride
    dh, dw = dilation
    oh, ow = out_hw
    hp = (oh - 1) * sh + (kh - 1) * dh + 1
    wp = (ow - 1) * sw + (kw - 1) * dw + 1
    xp = _padded(x, zp_in, zp_in, pad[0], pad[1], hp, wp, np.dtype(np.int32))
    if depth_multiplier > 1:
        xp = np.repeat(xp, depth_multiplier, axis=3)
    acc = np.zeros((x.shape[0], oh, ow, xp.shape[3]), dtype=np.int32)
    for ky in range(kh):
        for kx in range(kw):
            y0, x0 = ky * dh, kx * dw
            tap = xp[:, y0 : y0 + (oh - 1) * sh + 1 : sh, x0 : x0 + (ow - 1) * sw + 1 : sw]
            acc += tap * w_taps[ky, kx]
    return requant.with_bias(acc, bias)


def phase_weights(wq: np.ndarray, stride: tuple[int, int], dtype: np.dtype) -> np.ndarray:
    """(w - zp_w) [O, KH, KW, C] rearranged for the sub-pixel form of TRANSPOSE_CONV: [Jh*Jw*C, sh*sw*O].

    Full-map row u = m*sh + a receives input row m - j through tap ky = a + j*sh (j < Jh = ceil(KH/sh)),
    so one GEMM row (a Jh x Jw input patch ending at (m, n)) yields the whole sh x sw output block.
    Missing taps are zeros, so each column sums exactly the scatter's contributions.
    """
    o, kh, kw, c = wq.shape
    sh, sw = stride
    jh, jw = -(-kh // sh), -(-kw // sw)
    wp = np.zeros((jh, jw, c, sh, sw, o), dtype=dtype)
    for py in range(jh):
        for px in range(jw):
            for a in range(sh):
                for b in range(sw):
                    ky, kx = a + (jh - 1 - py) * sh, b + (jw - 1 - px) * sw
                    if ky < kh and kx < kw:
                        wp[py, px, :, a, b, :] = wq[:, ky, kx, :].T
    return wp.reshape(jh * jw * c, sh * sw * o)


def transpose_conv(
    x: np.ndarray,
    w_phase: np.ndarray,
    bias: np.ndarray,
    *,
    kernel: tuple[int, int],
    stride: tuple[int, int],
    out_hw: tuple[int, int],
    pad: tuple[int, int],
    zp_in: int,
    requant: Requant,
) -> np.ndarray:
    """TRANSPOSE_CONV (§3.3) as one sub-pixel GEMM; `w_phase` from `phase_weights` (float).

    Equivalent to scattering every input pixel through every tap into the full
    ((H-1)*sh + KH) x ((W-1)*sw + KW) map and cropping [pad : pad + out], without the scatter.
    """
    n, _, _, ch = x.shape
    kh, kw = kernel
    sh, sw = stride
    oh, ow = out_hw
    jh, jw = -(-kh // sh), -(-kw // sw)
    o = w_phase.shape[1] // (sh * sw)
    mh, mw = -(-(pad[0] + oh) // sh), -(-(pad[1] + ow) // sw)
    # input padded by J-1 zeros before and up to the last block after: patch (m, n) = rows m..m+J-1
    xp = _padded(x, zp_in, zp_in, jh - 1, jw - 1, mh + jh - 1, mw + jw - 1, w_phase.dtype)
    k = w_phase.shape[0]
    out = np.empty((n, oh, ow, o), dtype=requant.dtype)
    rows = max(1, min(mh, BLOCK_ELEMENTS // max(1, mw * k), ACC_BLOCK // max(1, mw * sh * sw * o)))
    for b in range(n):
        xb = xp[b]
        s0, s1, s2 = xb.strides
        view = as_strided(xb, shape=(mh, mw, jh, jw, ch), strides=(s0, s1, s0, s1, s2))
        for m0 in range(0, mh, rows):
            m1 = min(mh, m0 + rows)
            # full-map rows [m0*sh, m1*sh) intersected with the crop [pad0, pad0 + oh)
            u0, u1 = max(m0 * sh, pad[0]), min(m1 * sh, pad[0] + oh)
            if u0 >= u1:
                continue
            blocks = (view[m0:m1].reshape(-1, k) @ w_phase).reshape(m1 - m0, mw, sh, sw, o)
            full = blocks.transpose(0, 2, 1, 3, 4).reshape((m1 - m0) * sh, mw * sw, o)
            acc = full[u0 - m0 * sh : u1 - m0 * sh, pad[1] : pad[1] + ow].reshape(-1, o)
            out[b, u0 - pad[0] : u1 - pad[0]] = requant.with_bias(acc, bias).reshape(u1 - u0, ow, o)
    return out


def fully_connected(
    x: np.ndarray,
    w_cols: np.ndarray,
    bias: np.ndarray,
    *,
    center: int,
    out_shape: tuple[int, ...],
    requant: Requant | DoubleRequant,
) -> np.ndarray:
    """FULLY_CONNECTED: x flattened to [B, I]; `w_cols` = (w - zp_w).T as float [I, O]; folded bias."""
    i = w_cols.shape[0]
    xs = np.subtract(x.reshape(-1, i), center, dtype=w_cols.dtype)
    acc = (xs @ w_cols).astype(np.int64)
    acc += bias
    return requant(acc).reshape(out_shape)
