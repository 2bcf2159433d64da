"""Fixed-point primitives against a Python big-integer transcription of spec §1 (hypothesis)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from payload.model.kernels.conv import Requant
from payload.model.kernels.quant import (
    INT32_MAX,
    INT32_MIN,
    activation_range,
    mbqm,
    mbqm_fast,
    quantize_multiplier,
    rdbpot,
    round_half_away,
    srdhm,
    wrap32,
)

I32 = st.integers(INT32_MIN, INT32_MAX)


def ref_srdhm(a: int, b: int) -> int:
    if a == b == INT32_MIN:
        return INT32_MAX
    p = a * b
    nudge = 2**30 if p >= 0 else 1 - 2**30
    q = abs(p + nudge) // 2**31  # C division truncates toward zero
    return q if p + nudge >= 0 else -q


def ref_rdbpot(x: int, e: int) -> int:
    mask = (1 << e) - 1
    rem = x & mask
    thr = (mask >> 1) + (1 if x < 0 else 0)
    return (x >> e) + (1 if rem > thr else 0)


def ref_mbqm(x: int, m: int, s: int) -> int:
    left, right = max(s, 0), max(-s, 0)
    v = ((x << left) + 2**31) % 2**32 - 2**31
    return ref_rdbpot(ref_srdhm(v, m), right)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(I32, I32), min_size=1, max_size=50))
def test_srdhm(pairs):
    a = np.array([p[0] for p in pairs])
    b = np.array([p[1] for p in pairs])
    assert srdhm(a, b).tolist() == [ref_srdhm(x, y) for x, y in pairs]


def test_srdhm_saturates_only_min_times_min():
    assert srdhm(np.array([INT32_MIN]), INT32_MIN)[0] == INT32_MAX
    assert srdhm(np.array([INT32_MIN]), INT32_MAX)[0] == ref_srdhm(INT32_MIN, INT32_MAX)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(I32, st.integers(0, 31)), min_size=1, max_size=50))
def test_rdbpot_rounds_half_away_from_zero(pairs):
    x = np.array([p[0] for p in pairs])
    e = np.array([p[1] for p in pairs])
    assert rdbpot(x, e).tolist() == [ref_rdbpot(v, k) for v, k in pairs]
    assert rdbpot(np.array([5, -5, 6, -6]), 1).tolist() == [3, -3, 3, -3]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(I32, st.integers(2**30, INT32_MAX), st.integers(-31, 8)), min_size=1, max_size=50))
def test_mbqm_and_fast_path(triples):
    x = np.array([t[0] for t in triples])
    m = np.array([t[1] for t in triples])
    s = np.array([t[2] for t in triples])
    expected = [ref_mbqm(*t) for t in triples]
    assert mbqm(x, m, s).tolist() == expected
    assert mbqm_fast(x, m, s).tolist() == expected


@settings(max_examples=60, deadline=None)
@given(
    acc=st.lists(st.integers(-(2**26), 2**26), min_size=4, max_size=4),
    bias=st.lists(st.integers(-(2**26), 2**26), min_size=4, max_size=4),
    m=st.integers(2**30, INT32_MAX),
    s=st.integers(-20, 0),
    zp=st.integers(-128, 127),
)
def test_requant_with_folded_bias_equals_plain_requant(acc, bias, m, s, zp):
    rq = Requant(np.full(4, m), np.full(4, s), zp, -128, 127, np.dtype(np.int8))
    a = np.array(acc, dtype=np.float64).reshape(1, 4)
    b = np.array(bias, dtype=np.int64)
    expected = [max(-128, min(127, ref_mbqm(x + y, m, s) + zp)) for x, y in zip(acc, bias, strict=True)]
    assert rq.with_bias(a, b).ravel().tolist() == expected
    assert rq(a.astype(np.int64) + b).ravel().tolist() == expected


@settings(max_examples=60, deadline=None)
@given(st.floats(1e-9, 1e4) | st.floats(-1e4, -1e-9))
def test_quantize_multiplier_reconstructs_the_real(d):
    m, s = quantize_multiplier(d)
    if m == 0:
        assert abs(d) < 2**-31
        return
    assert 2**30 <= abs(m) <= 2**31 or m == -(2**31)
    assert math.isclose(m * 2.0 ** (s - 31), d, rel_tol=2**-30)


def test_quantize_multiplier_edge_cases():
    assert quantize_multiplier(0.0) == (0, 0)
    assert quantize_multiplier(1.0) == (2**30, 1)
    assert quantize_multiplier(2.0**-40) == (0, 0)
    assert quantize_multiplier(1 - 2**-40) == (2**30, 1)  # rounds up to 2^31 -> renormalized


def test_round_half_away_and_wrap():
    assert round_half_away(np.array([0.5, -0.5, 1.5, -2.5, 0.49999999999999994])).tolist() == [
        1,
        -1,
        2,
        -3,
        0,
    ]
    assert wrap32(np.array([2**31, -(2**31) - 1, 5])).tolist() == [INT32_MIN, INT32_MAX, 5]


def test_activation_range():
    assert activation_range("NONE", 0.1, 3, np.dtype(np.int8)) == (-128, 127)
    assert activation_range("RELU", 0.1, 3, np.dtype(np.int8)) == (3, 127)
    assert activation_range("RELU6", 0.1, 3, np.dtype(np.int8)) == (3, 63)
    assert activation_range("RELU_N1_TO_1", 0.1, 130, np.dtype(np.uint8)) == (120, 140)
