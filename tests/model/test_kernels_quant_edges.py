"""Deterministic edge grids for the fixed-point primitives (the hypothesis tests in
test_kernels_quant.py sample these cases too rarely to be a reliable guard: mutation testing
showed rounding changes at a right shift of 1 slipping through)."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
from test_kernels_quant import ref_mbqm, ref_rdbpot, ref_srdhm

from payload.model.kernels.quant import (
    INT32_MAX,
    INT32_MIN,
    activation_range,
    f32,
    mbqm,
    mbqm_fast,
    quantize_multiplier,
    rdbpot,
    single_rounding_mbqm,
    srdhm,
    wrap32,
)

EDGE = [0, 1, -1, 2, -2, 3, -3, 5, -5, 7, -7, 2**15 + 1, -(2**15) - 1, 2**30, -(2**30), 2**30 + 3,
        INT32_MAX, INT32_MIN, INT32_MAX - 1, INT32_MIN + 1]  # fmt: skip
RNG = np.random.default_rng(1234)
VALUES = EDGE + RNG.integers(INT32_MIN, INT32_MAX, 120, endpoint=True).tolist()
MULTS = [2**30, 2**30 + 1, 1518500250, INT32_MAX]


def _grid():
    """Every (x, M, shift) for shifts -31..8 in ONE call, so right shifts 0, 1 and more coexist."""
    xs, ms, ss = [], [], []
    for s in range(-31, 9):
        for m in MULTS:
            xs += VALUES
            ms += [m] * len(VALUES)
            ss += [s] * len(VALUES)
    return np.array(xs, np.int64), np.array(ms, np.int64), np.array(ss, np.int64)


def test_mbqm_and_fast_path_on_the_whole_grid():
    x, m, s = _grid()
    expected = [ref_mbqm(int(a), int(b), int(c)) for a, b, c in zip(x, m, s, strict=True)]
    assert mbqm(x, m, s).tolist() == expected
    assert mbqm_fast(x, m, s).tolist() == expected


@pytest.mark.parametrize("shift", [0, -1, -2, 3])
def test_mbqm_fast_per_shift_alone(shift):
    x = np.array(VALUES, np.int64)
    s = np.full(x.shape, shift)
    for m in MULTS:
        assert mbqm_fast(x, np.full(x.shape, m), s).tolist() == [ref_mbqm(int(v), m, shift) for v in VALUES]


def test_mbqm_fast_leaves_its_argument_alone():
    x = np.array(VALUES, np.int64)
    before = x.copy()
    mbqm_fast(x, np.full(x.shape, MULTS[1]), np.full(x.shape, -3))
    assert np.array_equal(x, before)


def test_int32_inputs_are_widened_before_multiplying():
    """int32 arrays (accumulators straight from a GEMM) must not overflow in a*b or x << s."""
    x32 = np.array(VALUES, np.int32)
    m32 = np.full(x32.shape, MULTS[2], np.int32)
    assert srdhm(x32, m32).tolist() == [ref_srdhm(int(v), MULTS[2]) for v in VALUES]
    assert mbqm(x32, m32, np.full(x32.shape, 2, np.int32)).tolist() == [ref_mbqm(int(v), MULTS[2], 2)
                                                                        for v in VALUES]  # fmt: skip
    assert mbqm_fast(x32, m32, np.full(x32.shape, -4, np.int32)).tolist() == [
        ref_mbqm(int(v), MULTS[2], -4) for v in VALUES
    ]
    e32 = np.full(x32.shape, 5, np.int32)
    assert rdbpot(x32, e32).tolist() == [ref_rdbpot(int(v), 5) for v in VALUES]
    assert wrap32(x32).tolist() == VALUES  # int32 in: unchanged, no overflow on the way


def test_wrap32_edges():
    big = np.array([INT32_MAX + 1, INT32_MIN - 1, 2**32, -(2**32), 2**40 + 5, INT32_MAX, INT32_MIN])
    assert wrap32(big).tolist() == [INT32_MIN, INT32_MAX, 0, 0, 5, INT32_MAX, INT32_MIN]


def test_srdhm_saturation_in_a_mixed_array():
    a = np.array([INT32_MIN, 5, INT32_MIN, -7])
    b = np.array([INT32_MIN, 1 << 30, 3, INT32_MIN])
    assert srdhm(a, b).tolist() == [ref_srdhm(int(p), int(q)) for p, q in zip(a, b, strict=True)]
    assert srdhm(a, b)[0] == INT32_MAX


def test_rdbpot_ties_on_both_sides_of_zero():
    x = np.array([-1, 0, 1, -2, 2, -3, 3, -4, 4, -5, 5, -6, 6])
    for e in (0, 1, 2, 31):
        assert rdbpot(x, e).tolist() == [ref_rdbpot(int(v), e) for v in x]


def test_single_rounding_is_x_times_the_real_multiplier_rounded_once_with_ties_up():
    """Spec 1.4: y = round(x * M / 2^(31-s)), one rounding, ties toward +inf (exact fractions)."""
    grid = [
        (x, m, s)
        for s in range(-31, 31)
        for m in (0, 1, 2**30, 2**30 + 1, 1518500250, INT32_MAX)
        for x in [*EDGE, 6, -6, 2**20 + 2**19]
    ]
    want = [math.floor(Fraction(x * m, 2 ** (31 - s)) + Fraction(1, 2)) for x, m, s in grid]
    x, m, s = (np.array(c, np.int32) for c in zip(*grid, strict=True))  # int32 in, as from a GEMM
    assert single_rounding_mbqm(x, m, s).tolist() == want
    assert single_rounding_mbqm(-3, 2**30, 0).tolist() == -1  # -1.5 rounds up, not away from zero
    assert single_rounding_mbqm(3, 2**30, 0).tolist() == 2


def test_f32_is_the_nearest_float32():
    assert f32(1 + 2**-23) == 1 + 2**-23  # representable: kept
    assert f32(1 + 2**-25) == 1.0  # below float32 resolution: rounded to nearest
    assert f32(1 + 3 * 2**-25) == 1 + 2**-23
    assert f32(0.1) == 13421773 * 2**-27  # the float32 nearest 0.1
    assert isinstance(f32(0.1), float)


def test_quantize_multiplier_rounds_half_away_from_zero_on_both_signs():
    """Spec 1.6: M = round_half_away(q * 2^31). q = 0.5 + 2^-32 puts q * 2^31 exactly on a half."""
    assert quantize_multiplier(0.5 + 2**-32) == (2**30 + 1, 0)
    assert quantize_multiplier(-(0.5 + 2**-32)) == (-(2**30 + 1), 0)
    assert quantize_multiplier(0.5 + 2**-33) == (2**30, 0)  # below the half: down


@pytest.mark.parametrize("exp", [-2, 0, 1])
def test_a_multiplier_that_rounds_up_to_2_pow_31_moves_to_the_next_power_of_two(exp):
    """q * 2^31 rounding to 2^31 becomes M = 2^30 with the exponent one up, whatever the exponent."""
    m, s = quantize_multiplier((1 - 2**-33) * 2.0**exp)
    assert (m, s) == (2**30, exp + 1)
    assert m * 2.0 ** (s - 31) == 2.0**exp


def test_multipliers_below_2_pow_minus_32_flush_to_zero():
    assert quantize_multiplier(2**-32) == (2**30, -31)  # s = -31: the smallest kept
    assert quantize_multiplier(2**-33) == (0, 0)  # s = -32: flushed
    assert quantize_multiplier(0.0) == (0, 0)


def test_refusals_name_the_bad_value():
    for d in (float("nan"), float("inf")):
        with pytest.raises(ValueError, match=rf"^real multiplier {d} is not finite$"):
            quantize_multiplier(d)
    with pytest.raises(ValueError, match=r"^unsupported fused activation TANH$"):
        activation_range("TANH", 0.1, 0, np.int8)
