"""Probabilities from the model output, and the safe / danger / uncertain masks."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from payload.errors import ConfigError, ModelError
from payload.model.metadata import ModelMetadata
from payload.perception.masks import danger_mask, resolve_thresholds, safe_mask, unsafe_mask
from payload.perception.probabilities import safe_danger

probs = arrays(np.float32, (6, 7), elements=st.floats(0, 1, width=32))
theta = st.floats(0, 1)


def test_two_class_order_comes_from_metadata():
    p = np.zeros((2, 2, 2), np.float32)
    p[..., 0], p[..., 1] = 0.2, 0.8
    s, d = safe_danger(p, ModelMetadata(classes=("danger", "safe")))
    assert np.all(s == np.float32(0.8)) and np.all(d == np.float32(0.2))
    s, d = safe_danger(p, ModelMetadata(classes=("safe", "danger")))
    assert np.all(s == np.float32(0.2)) and np.all(d == np.float32(0.8))
    s, _ = safe_danger(p[None], ModelMetadata())  # batch dim tolerated
    assert s.shape == (2, 2)


def test_logistic_head_is_the_probability_of_its_one_class():
    p = np.full((3, 3, 1), 0.9, np.float32)
    s, d = safe_danger(p, ModelMetadata(classes=("safe",), safe_class="safe"))
    assert s[0, 0] == pytest.approx(0.9) and d[0, 0] == pytest.approx(0.1)
    s, d = safe_danger(p[..., 0], ModelMetadata(classes=("obstacle",), safe_class="obstacle"))
    assert s[0, 0] == pytest.approx(0.9)


def test_multi_class_danger_is_the_rest():
    p = np.zeros((1, 1, 3), np.float32)
    p[..., :] = (0.5, 0.3, 0.2)
    s, d = safe_danger(p, ModelMetadata(classes=("safe", "rock", "water"), safe_class="safe"))
    assert s[0, 0] == pytest.approx(0.5) and d[0, 0] == pytest.approx(0.5)


def test_channel_count_must_match_metadata():
    with pytest.raises(ModelError, match="3 channels"):
        safe_danger(np.zeros((2, 2, 3), np.float32), ModelMetadata())
    with pytest.raises(ModelError, match="1-channel"):
        safe_danger(np.zeros((2, 2, 1), np.float32), ModelMetadata())
    with pytest.raises(ModelError, match="shape"):
        safe_danger(np.zeros((2, 2, 2, 2, 2), np.float32), ModelMetadata())


def test_thresholds_resolution():
    assert resolve_thresholds(-1, -1, 0.6) == pytest.approx((0.6, 0.4))
    assert resolve_thresholds(0.7, -1) == pytest.approx((0.7, 0.3))
    assert resolve_thresholds(0.7, 0.8) == (0.7, 0.8)
    with pytest.raises(ConfigError, match="theta_danger"):
        resolve_thresholds(0.5, 1.5)


@settings(max_examples=100, deadline=None)
@given(probs, probs, theta, theta)
def test_masks_partition_the_pixels(ps, pd, ts, td):
    safe = safe_mask(ps, pd, ts, td)
    danger = danger_mask(pd, td)
    unsafe = unsafe_mask(ps, pd, ts, td)
    assert np.array_equal(unsafe, ~safe)
    assert not np.any(safe & danger)  # never both


@settings(max_examples=100, deadline=None)
@given(probs, probs, theta, theta, st.floats(0, 0.5), st.floats(0, 0.5))
def test_stricter_thresholds_never_add_safe_pixels(ps, pd, ts, td, more, less):
    """Raising θs, or lowering θd (more pixels count as danger), can only shrink the safe mask."""
    safe = safe_mask(ps, pd, ts, td)
    assert not np.any(safe_mask(ps, pd, min(ts + more, 1.0), td) & ~safe)
    assert not np.any(safe_mask(ps, pd, ts, max(td - less, 0.0)) & ~safe)


# P(safe), P(danger), θs, θd -> (safe, danger): the spec's rule written out case by case
CASES = [
    (0.7, 0.2, 0.6, 0.5, True, False),  # confident safe
    (0.6, 0.2, 0.6, 0.5, True, False),  # P(safe) = θs counts as safe
    (0.59, 0.2, 0.6, 0.5, False, False),  # just below θs: uncertain
    (0.7, 0.5, 0.6, 0.5, False, True),  # P(danger) = θd counts as danger, even with P(safe) >= θs
    (0.7, 0.49, 0.6, 0.5, True, False),  # just below θd
    (0.3, 0.7, 0.6, 0.5, False, True),  # confident danger
    (0.55, 0.45, 0.6, 0.6, False, False),  # neither: the uncertain band (θs + θd > 1)
    (1.0, 0.0, 1.0, 0.0, False, True),  # θd = 0: everything is danger
    (0.0, 0.0, 0.0, 1.0, True, False),  # θs = 0, θd = 1: everything not certainly dangerous is safe
]


@pytest.mark.parametrize(("ps", "pd", "ts", "td", "is_safe", "is_danger"), CASES)
def test_mask_truth_table(ps, pd, ts, td, is_safe, is_danger):
    a, b = np.array([ps], np.float32), np.array([pd], np.float32)
    ts, td = float(np.float32(ts)), float(np.float32(td))
    assert bool(safe_mask(a, b, ts, td)[0]) == is_safe
    assert bool(danger_mask(b, td)[0]) == is_danger
    assert bool(unsafe_mask(a, b, ts, td)[0]) == (not is_safe)


@settings(max_examples=100, deadline=None)
@given(probs, st.floats(0.01, 0.99))
def test_complementary_thresholds_on_a_softmax_leave_no_uncertain_band(ps, ts):
    pd = 1.0 - ps.astype(np.float64)
    safe = safe_mask(ps.astype(np.float64), pd, ts, 1.0 - ts)
    away = np.abs(ps - ts) > 1e-6  # away from the threshold itself
    assert np.array_equal(safe[away], (ps >= ts)[away])


def test_uncertain_band_is_unsafe():
    ps, pd = np.array([0.55]), np.array([0.45])
    # θs = 0.6, θd = 0.6: 0.55 is neither confidently safe nor confidently dangerous
    assert unsafe_mask(ps, pd, 0.6, 0.6)[0] and not danger_mask(pd, 0.6)[0]


def test_nan_probabilities_are_unsafe():
    """A broken output (NaN) must never read as safe."""
    nan = np.full((3, 3), np.nan, np.float32)
    ok = np.full((3, 3), 0.9, np.float32)
    assert unsafe_mask(nan, 1 - ok, 0.5, 0.5).all()
    assert unsafe_mask(ok, nan, 0.5, 0.5).all()
