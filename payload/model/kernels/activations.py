"""PRELU, LEAKY_RELU, standalone RELU/RELU6/RELU_N1_TO_1 and LOGISTIC (spec §3.5–3.7, LiteRT source)."""

from __future__ import annotations

import numpy as np

from payload.model.kernels.quant import QRANGE, mbqm, round_half_away, wrap32


def prelu(
    x: np.ndarray,
    alpha_offset: np.ndarray,
    *,
    zp_in: int,
    zp_out: int,
    pos: tuple[int, int],
    neg: tuple[int, int],
) -> np.ndarray:
    """y = zp_out + MBQM(d, pos) if d >= 0 else zp_out + MBQM(wrap32(d*(a - zp_a)), neg); d = x - zp_in.

    `alpha_offset` is (alpha_q - zp_alpha) as int64, already broadcastable against x.
    """
    d = x.astype(np.int64) - zp_in
    y = np.where(d >= 0, mbqm(d, *pos), mbqm(wrap32(d * alpha_offset), *neg)) + zp_out
    lo, hi = QRANGE[x.dtype]
    return np.clip(y, lo, hi).astype(x.dtype)


def leaky_relu(
    x: np.ndarray, *, zp_in: int, zp_out: int, identity: tuple[int, int], alpha: tuple[int, int]
) -> np.ndarray:
    """y = zp_out + MBQM(d, identity) for d >= 0, else zp_out + MBQM(d, alpha) (M may be negative)."""
    d = x.astype(np.int64) - zp_in
    y = np.where(d >= 0, mbqm(d, *identity), mbqm(d, *alpha)) + zp_out
    lo, hi = QRANGE[x.dtype]
    return np.clip(y, lo, hi).astype(x.dtype)


def relu_x(
    x: np.ndarray, *, zp_in: int, zp_out: int, multiplier: tuple[int, int], lo: int, hi: int
) -> np.ndarray:
    """Standalone RELU family: clamp(zp_out + MBQM(x - zp_in, M, s), lo, hi)."""
    y = mbqm(x.astype(np.int64) - zp_in, *multiplier) + zp_out
    return np.clip(y, lo, hi).astype(x.dtype)


def logistic_table(dtype: np.dtype, s_in: float, zp_in: int, s_out: float, zp_out: int) -> np.ndarray:
    """The 256-entry LUT LiteRT's reference LOGISTIC uses for 8-bit types, indexed by the raw byte.

    Per value v: f = float32(s_in * (v - zp_in)); t = 1/(1 + expf(-f)) in float32;
    q = clamp(int(round_half_away(t * float32(1/s_out)) + zp_out)).
    """
    lo, hi = QRANGE[np.dtype(dtype)]
    vals = np.arange(lo, hi + 1, dtype=np.int64)
    f = np.float32(s_in) * (vals - zp_in).astype(np.float32)
    e = np.exp(-f.astype(np.float64)).astype(np.float32)  # correctly rounded expf
    t = np.float32(1.0) / (np.float32(1.0) + e)
    inv = np.float32(1.0) / np.float32(s_out)
    q = round_half_away((t * inv).astype(np.float32)).astype(np.float32) + np.float32(zp_out)
    q = np.clip(q.astype(np.int64), lo, hi).astype(dtype)
    table = np.empty(256, dtype=dtype)
    table[vals.astype(dtype).view(np.uint8)] = q
    return table


def lookup(x: np.ndarray, table: np.ndarray) -> np.ndarray:
    """Apply a 256-entry byte-indexed table."""
    return table[x.view(np.uint8)]


def all_codes(dtype: np.dtype) -> np.ndarray:
    """Every value of an 8-bit dtype, ordered by its byte (index i holds the value whose byte is i)."""
    return np.arange(256, dtype=np.uint8).view(dtype)


def lookup_per_channel(x: np.ndarray, tables: np.ndarray) -> np.ndarray:
    """Apply per-last-axis-channel 256-entry tables `tables[C, 256]` (byte-indexed)."""
    c = tables.shape[0]
    idx = x.view(np.uint8).astype(np.intp)
    if c > 1:
        idx += np.arange(c, dtype=np.intp) * 256
    return tables.ravel().take(idx)
