"""Landing pixel: always safe, clearance exact and >= the minimum, None when nothing qualifies."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from payload.perception.landing import (
    AMPLE_MARGIN,
    AMPLE_VIEW_SHARE,
    CHAMFER_FLOOR,
    HOLD_SHARE,
    choose_landing_pixel,
    clearance_map,
    clearance_px_from_metres,
    exact_clearance,
)


def brute_clearance(safe: np.ndarray) -> np.ndarray:
    """Euclidean distance of every pixel to the nearest unsafe pixel or the ring just outside."""
    h, w = safe.shape
    padded = np.zeros((h + 2, w + 2), bool)
    padded[1:-1, 1:-1] = safe
    uy, ux = np.nonzero(~padded)
    yy, xx = np.mgrid[0:h, 0:w]
    d = np.sqrt(((yy[..., None] + 1 - uy) ** 2 + (xx[..., None] + 1 - ux) ** 2).min(axis=-1))
    return np.where(safe, d, 0.0)


masks = arrays(np.bool_, st.tuples(st.integers(1, 24), st.integers(1, 24)), elements=st.booleans())


@st.composite
def structured_masks(draw):
    """Mostly safe masks with a few unsafe rectangles: the realistic case."""
    h, w = draw(st.integers(4, 40)), draw(st.integers(4, 40))
    m = np.ones((h, w), bool)
    for _ in range(draw(st.integers(0, 5))):
        y, x = draw(st.integers(0, h - 1)), draw(st.integers(0, w - 1))
        m[y : y + draw(st.integers(1, 12)), x : x + draw(st.integers(1, 12))] = False
    return m


@settings(max_examples=150, deadline=None)
@given(st.one_of(masks, structured_masks()), st.floats(0, 10))
def test_landing_pixel_is_safe_with_exact_clearance_at_least_the_minimum(safe, min_clear):
    truth = brute_clearance(safe)
    choice = choose_landing_pixel(safe, min_clear)
    if truth.max() < min_clear or not safe.any():
        assert choice is None  # never a target when nothing is safe enough
        return
    assert choice is not None
    assert safe[choice.y, choice.x]
    assert choice.clearance == pytest.approx(truth[choice.y, choice.x], abs=1e-9)
    assert choice.clearance >= min_clear
    assert choice.clearance >= truth.max() - 1.0  # near the best (chamfer estimate + tie band)


@settings(max_examples=150, deadline=None)
@given(st.one_of(masks, structured_masks()), st.data(), st.floats(0, 6), st.sampled_from([0.0, 2.0, 4.0]))
def test_an_allowed_mask_bounds_where_the_pixel_lies_but_not_how_its_clearance_is_measured(
    safe, data, min_clear, ample
):
    """The divert limit's mask: the pixel lies where it is allowed, its clearance is the one against
    the unsafe ground and the frame's outside only (the allowed mask's edge is no hazard), near the
    best of the allowed pixels, and there is none when no allowed pixel has the minimum."""
    allowed = data.draw(arrays(np.bool_, safe.shape, elements=st.booleans()), label="allowed")
    truth = brute_clearance(safe)
    choice = choose_landing_pixel(safe, min_clear, ample=ample, allowed=allowed)
    room = np.where(allowed, truth, 0.0)
    if room.max() < max(min_clear, 1e-9):
        assert choice is None
        return
    assert choice is not None
    assert allowed[choice.y, choice.x] and safe[choice.y, choice.x]
    assert choice.clearance == pytest.approx(truth[choice.y, choice.x], abs=1e-9)
    assert choice.clearance >= min_clear
    if ample == 0:
        assert choice.clearance >= room.max() - 1.0


def test_a_site_at_the_allowed_masks_edge_keeps_its_room():
    """All safe, the pixel allowed only in the left half: the choice is the left half's most open
    pixel against the frame's edges (column 9 of 20, clearance 10), not the middle of the left half,
    which an edge counted as a hazard would make it."""
    safe = np.ones((21, 20), bool)
    allowed = np.zeros_like(safe)
    allowed[:, :10] = True
    c = choose_landing_pixel(safe, 1.0, allowed=allowed)
    assert (c.x, c.y) == (9, 10) and c.clearance == pytest.approx(10.0)
    assert choose_landing_pixel(safe, 1.0, allowed=np.zeros_like(safe)) is None
    assert choose_landing_pixel(safe, 11.0, allowed=allowed) is None  # the room, not the allowed ground


@settings(max_examples=100, deadline=None)
@given(st.one_of(masks, structured_masks()))
def test_exact_clearance_matches_brute_force(safe):
    truth = brute_clearance(safe)
    approx = clearance_map(safe)
    for y, x in zip(*np.nonzero(safe), strict=True):
        assert exact_clearance(safe, int(x), int(y), float(approx[y, x]) * 0.5) == pytest.approx(truth[y, x])
    assert np.allclose(approx, truth, rtol=0.03, atol=0.05)  # the chamfer map is close
    assert (approx >= truth * CHAMFER_FLOOR - 1e-5).all()  # never below the floor the ample rule relies on


def test_nothing_safe_gives_none():
    assert choose_landing_pixel(np.zeros((8, 8), bool), 0.0) is None
    assert choose_landing_pixel(np.ones((8, 8), bool), 5.0) is None  # the frame edge limits clearance to 4


def test_all_safe_picks_the_centre():
    c = choose_landing_pixel(np.ones((21, 31), bool), 1.0)
    assert (c.x, c.y) == (15, 10) and c.clearance == 11.0


def test_the_largest_clearing_wins():
    safe = np.zeros((40, 80), bool)
    safe[5:15, 5:15] = True  # small clearing
    safe[5:35, 40:75] = True  # large clearing
    c = choose_landing_pixel(safe, 2.0)
    assert 40 <= c.x < 75 and 5 <= c.y < 35 and c.clearance >= 14


def test_ties_go_toward_the_centre():
    safe = np.zeros((30, 90), bool)
    safe[5:25, 5:25] = True  # two equal clearings, the right one nearer the centre column 44.5
    safe[5:25, 50:70] = True
    c = choose_landing_pixel(safe, 1.0)
    assert 50 <= c.x < 70


def test_hysteresis_keeps_a_good_previous_choice():
    safe = np.zeros((40, 100), bool)
    safe[5:35, 5:35] = True  # clearance 15
    safe[4:36, 60:92] = True  # clearance 16: a little better
    fresh = choose_landing_pixel(safe, 1.0)
    assert fresh.x >= 60
    kept = choose_landing_pixel(safe, 1.0, previous=(19.0, 19.0), hysteresis=3.0)
    assert (kept.x, kept.y) == (19, 19) and kept.clearance == 15.0
    moved = choose_landing_pixel(safe, 1.0, previous=(19.0, 19.0), hysteresis=0.5)
    assert moved.x >= 60  # not good enough within the hysteresis: move
    safe[19, 19] = False  # the previous pixel became unsafe: never kept
    after = choose_landing_pixel(safe, 1.0, previous=(19.0, 19.0), hysteresis=30.0)
    assert (after.x, after.y) != (19, 19) and safe[after.y, after.x]


def test_hysteresis_never_keeps_a_pixel_below_the_minimum():
    safe = np.ones((40, 40), bool)
    safe[:, :4] = False
    c = choose_landing_pixel(safe, 6.0, previous=(5.0, 20.0), hysteresis=100.0)
    assert c.clearance >= 6.0 and (c.x, c.y) != (5, 20)


def test_clearance_from_metres():
    # 2 m at 20 m range with a 1000 px focal length: 100 px
    assert clearance_px_from_metres(2.0, 20.0, 1000.0) == pytest.approx(100.0)
    with pytest.raises(ValueError):
        clearance_px_from_metres(2.0, 0.0, 1000.0)


def test_exact_fallback_never_returns_a_pixel_below_the_minimum():
    """Regression: the fallback's tie band (best - 0.5) must not admit pixels under the minimum."""
    from payload.perception.landing import _fallback_exact

    safe = np.zeros((21, 21), bool)
    safe[9:12, 9:12] = True  # 3x3 block at the centre: clearance 2
    yy, xx = np.mgrid[0:21, 0:21]
    safe[(yy - 3) ** 2 + (xx - 3) ** 2 <= 4] = True  # a radius-2 disk in a corner: clearance sqrt(5)
    c = _fallback_exact(safe, 2.1)  # best sqrt(5) = 2.236; the centre block (2.0) is in the tie band
    assert (c.x, c.y) == (3, 3) and c.clearance == pytest.approx(5**0.5)
    c = choose_landing_pixel(safe, 2.1)
    assert (c.x, c.y) == (3, 3)
    assert _fallback_exact(safe, 2.3) is None
    c = _fallback_exact(safe, 1.0)  # a lower minimum: the centre block is in the tie band and wins
    assert (c.x, c.y, c.clearance) == (10, 10, 2.0)


def _oracle_fallback(safe: np.ndarray, min_clear: float):
    """The fallback's rule on a brute-force exact clearance: among pixels within TIE_PX of the best
    clearance (never below the minimum), the one nearest the image centre ((w-1)/2, (h-1)/2), the
    first in row-major order on a tie; None when even the best is under the minimum or nothing is safe.
    The comparison is done in float32 like the transform's values, so both sides see the same band."""
    from payload.perception.landing import TIE_PX

    exact = brute_clearance(safe)
    d32 = exact.astype(np.float32)
    best = float(d32.max())
    if best < min_clear or best <= 0:
        return None
    h, w = safe.shape
    ys, xs = np.nonzero(d32 >= max(best - TIE_PX, min_clear))
    far = [(x - (w - 1) / 2) ** 2 + (y - (h - 1) / 2) ** 2 for x, y in zip(xs, ys, strict=True)]
    i = far.index(min(far))
    x, y = int(xs[i]), int(ys[i])
    return (x, y, float(exact[y, x])) if exact[y, x] >= min_clear else None


def _random_masks(n: int, seed: int):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        h, w = (int(v) for v in rng.integers(3, 25, 2))
        if rng.random() < 0.5:
            yield rng.random((h, w)) < rng.uniform(0.5, 0.97)  # scattered hazards
        else:
            m = np.ones((h, w), bool)
            for _ in range(int(rng.integers(0, 5))):
                y, x = int(rng.integers(0, h)), int(rng.integers(0, w))
                m[y : y + int(rng.integers(1, 8)), x : x + int(rng.integers(1, 8))] = False
            yield m


@pytest.mark.parametrize("min_clear", [0.0, 0.5, 1.0, 1.7, 2.6, 3.3])
def test_exact_fallback_follows_the_rule_on_a_brute_force_transform(min_clear):
    from payload.perception.landing import _fallback_exact

    for safe in _random_masks(120, seed=round(min_clear * 10)):
        got = _fallback_exact(safe, min_clear)
        want = _oracle_fallback(safe, min_clear)
        if want is None:
            assert got is None, safe.astype(int)
        else:
            assert got is not None, safe.astype(int)
            assert (got.x, got.y) == want[:2], safe.astype(int)
            assert got.clearance == pytest.approx(want[2], abs=1e-9)


def test_exact_fallback_edge_cases():
    from payload.perception.landing import _fallback_exact

    assert _fallback_exact(np.zeros((5, 5), bool), 0.0) is None  # nothing safe is never a target
    one = np.zeros((5, 5), bool)
    one[1, 3] = True
    assert _fallback_exact(one, 0.5) == choose_landing_pixel(one, 0.5)  # a lone safe pixel: clearance 1
    c = _fallback_exact(one, 0.5)
    assert (c.x, c.y, c.clearance) == (3, 1, 1.0)
    c = _fallback_exact(np.ones((5, 5), bool), 3.0)  # the best clearance is exactly the minimum
    assert (c.x, c.y, c.clearance) == (2, 2, 3.0)
    assert _fallback_exact(np.ones((5, 5), bool), 3.0001) is None


def test_exact_fallback_rechecks_the_float32_transform_against_the_exact_clearance():
    """float32(sqrt 5) = 2.23606801 is above sqrt 5 = 2.23606798: a minimum between the two passes
    the transform's test but not the exact one, and the exact one decides (uncertain means unsafe)."""
    from payload.perception.landing import _fallback_exact

    safe = np.zeros((21, 21), bool)
    yy, xx = np.mgrid[0:21, 0:21]
    safe[(yy - 10) ** 2 + (xx - 10) ** 2 <= 4] = True  # a radius-2 disk: best clearance sqrt(5)
    assert float(np.float32(5**0.5)) > 2.236068 > 5**0.5
    assert _fallback_exact(safe, 2.236068) is None
    assert choose_landing_pixel(safe, 2.236068) is None
    c = _fallback_exact(safe, 5**0.5)
    assert (c.x, c.y, c.clearance) == (10, 10, 5**0.5)


def test_an_unsafe_pixel_has_no_clearance():
    safe = np.ones((9, 9), bool)
    safe[4, 4] = False
    assert exact_clearance(safe, 4, 4) == 0.0
    assert exact_clearance(safe, 4, 4, guess=3.0) == 0.0
    assert exact_clearance(safe, 5, 4) == 1.0


def _oracle_choice(safe: np.ndarray, min_clear: float):
    """The module doc's rule, written out with a brute-force exact clearance: candidates are the
    pixels whose chamfer estimate (OpenCV's 5x5 L2 mask) is within TIE_PX of the best, taken
    nearest the centre first (equal distances in row-major order); the first 8 are verified exactly
    and the first with exact clearance >= the minimum wins; else the exact fallback's rule."""
    import cv2

    from payload.perception.landing import TIE_PX

    if not safe.any():
        return None
    h, w = safe.shape
    padded = np.zeros((h + 2, w + 2), np.uint8)
    padded[1:-1, 1:-1] = safe
    chamfer = cv2.distanceTransform(padded, cv2.DIST_L2, 5)[1:-1, 1:-1]
    best = float(chamfer.max())
    exact = brute_clearance(safe)
    cands = sorted(
        ((x - (w - 1) / 2) ** 2 + (y - (h - 1) / 2) ** 2, y, x)
        for y, x in zip(*np.nonzero(chamfer >= best - TIE_PX), strict=True)
    )
    for _, y, x in cands[:8]:
        if exact[y, x] >= min_clear:
            return (int(x), int(y), float(exact[y, x]))
    return _oracle_fallback(safe, min_clear)


@pytest.mark.parametrize("min_clear", [0.0, 1.0, 1.5, 2.0, 2.5, 3.0])
def test_the_landing_pixel_follows_the_rule_on_random_masks(min_clear):
    for safe in _random_masks(150, seed=100 + round(min_clear * 10)):
        got = choose_landing_pixel(safe, min_clear)
        want = _oracle_choice(safe, min_clear)
        assert (None if got is None else (got.x, got.y)) == (None if want is None else want[:2]), safe.astype(
            int
        )
        if got is not None:
            assert got.clearance == pytest.approx(want[2], abs=1e-9)


def test_the_centre_is_the_middle_of_the_rows_too():
    """Two equal clearings one above the other, at different distances from the middle row (h-1)/2."""
    h, w = 21, 21
    yy, xx = np.mgrid[0:h, 0:w]
    for upper, lower, nearest in ((7, 14, 7), (6, 13, 13)):  # middle row 10
        safe = ((yy - upper) ** 2 + (xx - 10) ** 2 <= 4) | ((yy - lower) ** 2 + (xx - 10) ** 2 <= 4)
        c = choose_landing_pixel(safe, 0.0)
        assert (c.x, c.y) == (10, nearest)


# --- the previous choice (hysteresis) --------------------------------------------------------------
OPEN = np.ones((9, 9), bool)  # clearance = distance to the frame's outside: 5 at the centre (4, 4)


def test_a_previous_choice_is_kept_down_to_best_minus_hysteresis_inclusive():
    c = choose_landing_pixel(OPEN, 0.0, previous=(3.0, 4.0), hysteresis=1.0)  # clearance 4 = 5 - 1
    assert (c.x, c.y, c.clearance) == (3, 4, 4.0)
    c = choose_landing_pixel(OPEN, 4.0, previous=(4.0, 3.0), hysteresis=1.0)  # also exactly the minimum
    assert (c.x, c.y) == (4, 3)
    c = choose_landing_pixel(OPEN, 0.0, previous=(3.0, 4.0), hysteresis=0.9)
    assert (c.x, c.y) == (4, 4)


def test_without_hysteresis_a_previous_choice_is_kept_only_if_it_is_as_good_as_the_best():
    assert choose_landing_pixel(OPEN, 0.0, previous=(3.0, 4.0)) == choose_landing_pixel(OPEN, 0.0)
    c = choose_landing_pixel(OPEN, 0.0, previous=(4.4, 3.6))  # rounds to the centre itself
    assert (c.x, c.y) == (4, 4)


def test_a_previous_choice_on_the_first_row_or_column_can_be_kept():
    for prev in ((0.0, 4.0), (4.0, 0.0)):
        c = choose_landing_pixel(OPEN, 0.0, previous=prev, hysteresis=10.0)
        assert (c.x, c.y) == prev


@pytest.mark.parametrize("prev", [(9.0, 4.0), (4.0, 9.0), (-1.0, 4.0), (4.0, -1.0), (-0.6, 4.0)])
def test_a_previous_choice_outside_the_mask_is_ignored(prev):
    c = choose_landing_pixel(OPEN, 0.0, previous=prev, hysteresis=10.0)
    assert (c.x, c.y) == (4, 4)


def test_a_previous_choice_that_became_unsafe_is_never_kept():
    safe = OPEN.copy()
    safe[2, 3] = False
    c = choose_landing_pixel(safe, 0.0, previous=(3.0, 2.0), hysteresis=100.0)
    assert safe[c.y, c.x] and (c.x, c.y) != (3, 2)


# --- ample clearance: the nearest pixel with enough room ------------------------------------------
def _slit_mask() -> np.ndarray:
    """CI found it: the pixels with room 4.4375 have exactly sqrt(20) = 4.47, which the chamfer map
    rates 2 * 2.1969 = 4.39; they were not candidates, and the rule fell back to the most open spot."""
    safe = np.ones((13, 12), bool)
    safe[0, 0] = False
    safe[:7, 8] = False
    return safe


@settings(max_examples=200, deadline=None)
@given(st.one_of(masks, structured_masks()), st.floats(0, 6), st.floats(0.5, 8))
@example(_slit_mask(), 0.0, 4.4375)
def test_ample_choice_is_the_nearest_to_the_centre_with_that_much_room(safe, min_clear, ample):
    """Oracle (brute-force Euclidean transform), need = max(ample capped to AMPLE_VIEW_SHARE of half the
    short side, minimum): the centre itself when it
    has `need`; else the nearest pixel with AMPLE_MARGIN * need; else the nearest with `need`; else
    the rule without `ample`."""
    exact = brute_clearance(safe)
    h, w = safe.shape
    need = max(min(ample, AMPLE_VIEW_SHARE * min(h, w) / 2), min_clear)
    got = choose_landing_pixel(safe, min_clear, ample=ample)
    yy, xx = np.mgrid[0:h, 0:w]
    d2 = (xx - (w - 1) / 2) ** 2 + (yy - (h - 1) / 2) ** 2
    cy, cx = round((h - 1) / 2), round((w - 1) / 2)
    if exact[cy, cx] >= need:
        assert (got.x, got.y) == (cx, cy)
        return
    for level in (need * AMPLE_MARGIN, need):
        roomy = exact >= level
        if roomy.any():
            assert got is not None and exact[got.y, got.x] >= level
            assert got.clearance == pytest.approx(exact[got.y, got.x], abs=1e-9)
            assert d2[got.y, got.x] <= d2[roomy].min() + 1e-9
            return
    assert got == choose_landing_pixel(safe, min_clear)


def test_the_vehicle_stays_where_it_has_ample_room_and_moves_deeper_in_when_it_has_not():
    """Two levels: the reference pixel itself with the ample clearance is kept (no creeping along an
    edge); from a pixel without it the target is one with AMPLE_MARGIN times as much."""
    safe = np.ones((41, 81), bool)
    safe[:, :30] = False
    stay = choose_landing_pixel(safe, 2.0, ample=6.0, reference=(36.0, 20.0))  # clearance 7 >= 6
    assert (stay.x, stay.y) == (36, 20)
    move = choose_landing_pixel(safe, 2.0, ample=6.0, reference=(33.0, 20.0))  # clearance 4 < 6
    assert (move.x, move.y) == (37, 20) and move.clearance == 8.0  # x - 29 >= 7.5


def test_an_ample_clearance_larger_than_the_view_is_capped_so_the_vehicle_still_stays():
    """Low over the ground 3 m can be more than the view holds: capped at AMPLE_VIEW_SHARE of half
    the short side (15 px here), a reference pixel with that much is kept instead of falling back to
    the most open spot (the centre)."""
    big = np.ones((41, 41), bool)
    c = choose_landing_pixel(big, 2.0, ample=100.0, reference=(25.0, 18.0))  # clearance 16 >= 15
    assert (c.x, c.y) == (25, 18)
    # clearance 11 < 15.375: move to the nearest with 1.25 x 15.375 = 19.2 (x, y in 19..21)
    c = choose_landing_pixel(big, 2.0, ample=100.0, reference=(30.0, 18.0))
    assert (c.x, c.y, c.clearance) == (21, 19, 20.0)


def test_ample_room_everywhere_gives_the_centre_and_ignores_a_previous_choice():
    big = np.ones((41, 41), bool)  # clearance 21 at the centre
    c = choose_landing_pixel(big, 2.0, previous=(8.0, 30.0), hysteresis=100.0, ample=6.0)
    assert (c.x, c.y) == (20, 20)


def test_ample_prefers_a_near_site_with_enough_room_to_the_most_open_one():
    safe = np.ones((41, 81), bool)
    safe[:, 36:40] = False  # a hedge just left of the centre (40, 20); the left field is the more open one
    safe[:, 60:] = False  # the right field ends 20 px to the right of the centre
    near = choose_landing_pixel(safe, 2.0, ample=6.0)
    most_open = choose_landing_pixel(safe, 2.0)
    # right of the hedge, as close to the centre as AMPLE_MARGIN * 6 = 7.5 px of room allows (x - 39 >= 7.5)
    assert (near.x, near.y, near.clearance) == (47, 20, 8.0)
    assert most_open.x < 36  # without `ample`: the more open field beyond the hedge
    narrow = safe.copy()
    narrow[:, :36] = False  # only the right field: 20 px wide, 10 px of room at most
    assert choose_landing_pixel(narrow, 2.0, ample=12.0) == choose_landing_pixel(narrow, 2.0)  # old rule


def _walk(ground: np.ndarray, start: tuple[int, int], view: int, steps: int, **rule) -> float:
    """A camera over a ground map that moves half-way to its chosen pixel each frame (a vehicle
    following its target); returns how far (in ground pixels) it ends from where it started."""
    y, x = start
    half = view // 2
    previous = None
    for _ in range(steps):
        window = ground[y - half : y + half + 1, x - half : x + half + 1]
        c = choose_landing_pixel(window, 3.0, previous=previous, **rule)
        if c is None:
            break
        dy, dx = round((c.y - half) / 2), round((c.x - half) / 2)
        y, x = y + dy, x + dx
        previous = (float(c.x - dx), float(c.y - dy))  # the same pixel of the next view, as decide() keeps it
    return float(np.hypot(y - start[0], x - start[1]))


def test_a_vehicle_following_its_target_over_open_ground_stops_instead_of_walking():
    """Open ground with scattered small hazards (a pasture with bushes): choosing the most open spot of
    each new view walks the vehicle on and on; the nearest spot with ample room brings it to a stop."""
    rng = np.random.default_rng(4)
    ground = np.ones((1200, 1200), bool)
    for yy, xx in rng.integers(0, 1200, (260, 2)):
        ground[yy : yy + 6, xx : xx + 6] = False
    start = (600, 600)
    ground[585:616, 585:616] = True  # the start itself is clear
    ample = _walk(ground, start, 121, 60, ample=12.0)
    most_open = _walk(ground, start, 121, 60, hysteresis=8.0)
    assert ample < 20.0
    assert most_open > 3 * ample + 20.0


def test_ample_choice_is_nearest_the_reference_pixel_where_the_vehicle_is():
    big = np.ones((41, 41), bool)
    assert choose_landing_pixel(big, 2.0, ample=6.0, reference=(30.0, 8.0)) == choose_landing_pixel(
        big, 2.0, ample=6.0, reference=(30.4, 7.6)
    )
    c = choose_landing_pixel(big, 2.0, ample=6.0, reference=(30.0, 8.0))
    assert (c.x, c.y) == (30, 8) and c.clearance >= 6.0
    c = choose_landing_pixel(big, 2.0, ample=6.0, reference=(60.0, -20.0))  # outside: the nearest corner
    assert (c.x, c.y) == (33, 7)  # clearance 8 >= 7.5 (AMPLE_MARGIN * 6): distance to the outside


# --- a held target: the ground point chosen before, seen in the new view --------------------------


def test_a_held_pixel_with_room_is_kept_over_the_nearest_new_site():
    """The vehicle is not over ample ground (reference at x 33, room 4 < 6); the target it was given
    (x 60, room 21) still has room: it stays the target instead of the nearest new site (x 37)."""
    safe = np.ones((41, 81), bool)
    safe[:, :30] = False
    c = choose_landing_pixel(safe, 2.0, ample=6.0, reference=(33.0, 20.0), held=(60.0, 20.0))
    assert (c.x, c.y, c.clearance) == (60, 20, 21.0)
    assert choose_landing_pixel(safe, 2.0, ample=6.0, reference=(33.0, 20.0)).x == 37  # without it


def test_a_held_pixel_is_kept_with_half_the_ample_room_but_never_under_the_minimum():
    safe = np.ones((41, 81), bool)
    safe[:, :30] = False  # a pixel at x has room x - 29
    kept = choose_landing_pixel(safe, 2.0, ample=6.0, reference=(33.0, 20.0), held=(32.0, 20.0))
    assert (kept.x, kept.clearance) == (32, HOLD_SHARE * 6.0)  # room 3 = HOLD_SHARE * 6: still held
    usual = choose_landing_pixel(safe, 2.0, ample=6.0, reference=(33.0, 20.0))
    assert choose_landing_pixel(safe, 2.0, ample=6.0, reference=(33.0, 20.0), held=(31.0, 20.0)) == usual
    strict = choose_landing_pixel(safe, 4.0, ample=6.0, reference=(33.0, 20.0), held=(32.0, 20.0))
    assert strict.clearance >= 6.0  # minimum 4 > room 3: not held


def test_with_a_hold_share_of_one_a_held_pixel_needs_all_the_ample_room():
    """Just above the commit height the service asks for the full ample room: the held pixel with
    half of it (x 32, room 3) gives way to the usual choice, one with all of it (x 40, room 11) stays."""
    safe = np.ones((41, 81), bool)
    safe[:, :30] = False  # a pixel at x has room x - 29
    ref = (33.0, 20.0)
    usual = choose_landing_pixel(safe, 2.0, ample=6.0, reference=ref)
    half = choose_landing_pixel(safe, 2.0, ample=6.0, reference=ref, held=(32.0, 20.0), hold_share=1.0)
    assert half == usual and half.clearance >= 6.0
    full = choose_landing_pixel(safe, 2.0, ample=6.0, reference=ref, held=(40.0, 20.0), hold_share=1.0)
    assert (full.x, full.clearance) == (40, 11.0)


def test_the_vehicle_over_ample_ground_stays_there_rather_than_fly_on_to_a_held_target():
    safe = np.ones((41, 81), bool)
    safe[:, :30] = False
    c = choose_landing_pixel(safe, 2.0, ample=6.0, reference=(40.0, 20.0), held=(60.0, 20.0))
    assert (c.x, c.y) == (40, 20)


def test_a_held_pixel_that_lost_its_room_or_left_the_view_gives_way_to_the_usual_rule():
    safe = np.ones((41, 81), bool)
    safe[:, :30] = False
    usual = choose_landing_pixel(safe, 2.0, ample=6.0, reference=(33.0, 20.0))
    for held in ((31.0, 20.0), (10.0, 20.0), (200.0, 20.0), (60.0, -5.0), (math.nan, 20.0)):
        assert choose_landing_pixel(safe, 2.0, ample=6.0, reference=(33.0, 20.0), held=held) == usual


def test_committed_the_held_pixel_is_kept_on_the_minimum_room_or_nothing_is_offered():
    """Commit: the held pixel wins even over a vehicle already above ample ground, and with only the
    minimum room; with less, or out of the view, or none held, the answer is None, never a new site."""
    safe = np.ones((41, 81), bool)
    safe[:, :30] = False  # a pixel at x has room x - 29
    ref = (60.0, 20.0)  # the vehicle is over ample ground
    c = choose_landing_pixel(safe, 2.0, ample=6.0, reference=ref, held=(32.0, 20.0), commit=True)
    assert (c.x, c.y, c.clearance) == (32, 20, 3.0)
    for held in ((30.0, 20.0), (10.0, 20.0), (200.0, 20.0), (math.nan, 20.0), None):
        assert choose_landing_pixel(safe, 2.0, ample=6.0, reference=ref, held=held, commit=True) is None
    allowed = np.zeros_like(safe)
    allowed[:, 50:] = True  # the divert limit still bounds it
    assert choose_landing_pixel(safe, 2.0, held=(32.0, 20.0), allowed=allowed, commit=True) is None


def _noisy_walk(ground: np.ndarray, view: int, steps: int, hold: bool, seed: int) -> int:
    """A camera over a ground map, seen by a model that errs (each view also calls a few random
    blobs unsafe), moving half-way to its target each frame; with `hold`, the target's ground point
    goes back in as the next view's `held` pixel. Returns how often the target moved on the ground
    (by more than 2 px)."""
    rng = np.random.default_rng(seed)
    half = view // 2
    y = x = ground.shape[0] // 2
    target, changes = None, 0
    for _ in range(steps):
        window = ground[y - half : y + half + 1, x - half : x + half + 1].copy()
        for by, bx in rng.integers(0, view - 8, (6, 2)):
            window[by : by + 8, bx : bx + 8] = False  # this view's false hazards
        held = (float(target[1] - x + half), float(target[0] - y + half)) if hold and target else None
        c = choose_landing_pixel(window, 3.0, ample=12.0, held=held)
        if c is None:
            break
        new = (y + c.y - half, x + c.x - half)
        changes += target is not None and abs(new[0] - target[0]) + abs(new[1] - target[1]) > 2
        target = new
        y, x = y + round((c.y - half) / 2), x + round((c.x - half) / 2)
    return changes


def test_holding_the_target_on_the_ground_keeps_it_through_each_views_small_errors():
    """Open ground with a few real hazards, seen by a model that adds false ones in each view: the
    nearest-ample rule alone re-picks a site whenever a false hazard trims the target's room;
    holding its ground point while it keeps half the ample room moves it less than half as often
    (measured: 330 moves in 10 runs of 60 frames without, 162 with)."""
    rng = np.random.default_rng(7)
    ground = np.ones((1200, 1200), bool)
    for yy, xx in rng.integers(0, 1200, (200, 2)):
        ground[yy : yy + 6, xx : xx + 6] = False
    ground[585:616, 585:616] = False  # a bush under the start: the vehicle must move off it
    free = sum(_noisy_walk(ground, 121, 60, False, s) for s in range(10))
    held = sum(_noisy_walk(ground, 121, 60, True, s) for s in range(10))
    assert 2 * held <= free
