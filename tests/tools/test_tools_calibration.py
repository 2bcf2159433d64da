"""Trimmed calibration: the images left out of int8 calibration are exactly the extreme ones."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tools.model.quantize import trimmed_selection


def test_an_image_with_rare_large_activations_is_left_out() -> None:
    rng = np.random.default_rng(0)
    maxima = rng.uniform(1.0, 2.0, size=(20, 5))
    maxima[7, 3] = 50.0  # one image drives one layer's range 25x wider than the others
    keep = trimmed_selection(maxima, 0.9, minimum=4)
    assert 7 not in keep
    assert all(maxima[i, 3] < 2.0 for i in keep)


def test_quantile_one_keeps_every_image_least_extreme_first() -> None:
    maxima = np.array([[3.0, 1.0], [1.0, 1.0], [2.0, 2.0]])
    keep = trimmed_selection(maxima, 1.0, minimum=1)
    assert sorted(keep) == [0, 1, 2]
    assert keep[0] == 1  # the image furthest inside every layer's limit comes first


def test_too_few_within_the_limits_falls_back_to_the_least_extreme_minimum() -> None:
    maxima = np.array([[1.0, 9.0], [9.0, 1.0], [5.0, 5.0], [4.0, 4.0]])
    keep = trimmed_selection(maxima, 0.5, minimum=3)
    # only [4, 4] is within both medians (4.5); then the least extreme: [5, 5], then [1, 9] (ties in order)
    assert keep == [3, 2, 0]


@pytest.mark.parametrize("q", [0.0, -0.1, 1.5])
def test_a_quantile_outside_0_1_is_refused(q: float) -> None:
    with pytest.raises(ValueError, match="quantile"):
        trimmed_selection(np.ones((3, 2)), q, minimum=1)


@settings(max_examples=60, deadline=None)
@given(
    st.integers(2, 30),
    st.integers(1, 6),
    st.floats(0.05, 1.0),
    st.integers(0, 2**31 - 1),
)
def test_kept_images_never_exceed_a_limit_unless_the_minimum_forces_it(n, layers, q, seed) -> None:
    maxima = np.random.default_rng(seed).lognormal(0.0, 1.0, size=(n, layers))
    keep = trimmed_selection(maxima, q, minimum=1)
    limits = np.quantile(maxima, q, axis=0)
    within = [i for i in range(n) if np.all(maxima[i] <= limits * (1 + 1e-9))]
    assert len(set(keep)) == len(keep) and keep
    if within:
        assert sorted(keep) == sorted(within)
