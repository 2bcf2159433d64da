"""Per-frame brightness normalization ("median-gamma"): the model's metadata turns it on; it maps the
frame's median to mid-grey, undoes a global gamma of the frame, and is what training applies."""

from __future__ import annotations

import dataclasses
import json

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from payload.config import PerceptionConfig
from payload.errors import ModelError
from payload.model.backend import TensorSpec
from payload.model.metadata import ModelMetadata, load_metadata
from payload.perception import preprocess as pp
from payload.perception.pipeline import Perception

SIZE = 64
SPEC = TensorSpec("image", (1, SIZE, SIZE, 1), np.dtype(np.uint8), 1 / 255, 0)
META = ModelMetadata(input_height=SIZE, input_width=SIZE, input_normalization="median-gamma")


def textured(seed: int, level: int) -> np.ndarray:
    """A smooth random texture around `level` (grey, SIZE x SIZE)."""
    rng = np.random.default_rng(seed)
    noise = cv2.GaussianBlur(rng.normal(0, 1, (SIZE, SIZE)), (0, 0), 2)
    return np.clip(level + 25 * noise / noise.std(), 1, 254).astype(np.uint8)


def test_median_level_is_numpys_lower_median():
    rng = np.random.default_rng(1)
    for n in (1, 2, 7, 64, 1000):
        img = rng.integers(0, 256, n).astype(np.uint8)
        assert pp.median_level(img) == int(np.sort(img)[(n - 1) // 2])


@given(st.integers(1, 254))
def test_the_chosen_gamma_puts_the_median_at_mid_grey_or_clamps(median):
    g = pp.median_gamma(median)
    lo, hi = pp.NORMALIZE_GAMMA_RANGE
    assert lo <= g <= hi
    if lo < g < hi:
        assert (median / 255) ** g == pytest.approx(pp.NORMALIZE_TARGET, abs=1e-9)
    assert pp.median_gamma(0) == lo and pp.median_gamma(255) == hi  # no log(0): a black view clamps


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000), st.integers(40, 200))
def test_normalized_median_is_mid_grey_and_order_is_kept(seed, level):
    img = textured(seed, level)
    out = pp.normalize_image(img, "median-gamma")
    assert abs(pp.median_level(out) - 128) <= 1
    order = np.argsort(img.ravel(), kind="stable")
    assert np.all(np.diff(out.ravel()[order].astype(int)) >= 0)  # a monotone map: no texture invented


@pytest.mark.parametrize("gamma", [0.6, 0.8, 1.25, 1.6])
def test_a_global_gamma_of_the_frame_is_undone(gamma):
    """What `payload validate --exposure` does to a video moves the normalized input by rounding only;
    without normalization the same exposure moves it by tens of levels."""
    img = textured(3, 110)
    exposed = cv2.LUT(img, pp.gamma_table(gamma))
    a, b = pp.normalize_image(img, "median-gamma"), pp.normalize_image(exposed, "median-gamma")
    assert np.abs(a.astype(int) - b.astype(int)).max() <= 3
    assert np.abs(img.astype(int) - exposed.astype(int)).mean() > 5


@given(st.integers(1, 254))
def test_the_half_strength_exponent_is_the_square_root_of_the_full_one(median):
    assert pp.median_gamma(median, 0.5) == pytest.approx(pp.median_gamma(median) ** 0.5, rel=1e-12)


@pytest.mark.parametrize("gamma", [0.6, 0.8, 1.25, 1.6])
def test_half_strength_leaves_a_global_gamma_at_its_square_root(gamma):
    """Half strength keeps half of the brightness in log terms: the frame exposed with gamma g
    normalizes to the unexposed frame's normalized image raised to g ** 0.5 (up to rounding)."""
    img = textured(3, 110)
    exposed = cv2.LUT(img, pp.gamma_table(gamma))
    a = pp.normalize_image(img, "median-gamma-half")
    b = pp.normalize_image(exposed, "median-gamma-half")
    expected = cv2.LUT(a, pp.gamma_table(gamma**0.5))
    assert np.abs(b.astype(int) - expected.astype(int)).max() <= 3
    full = pp.normalize_image(img, "median-gamma")
    assert abs(pp.median_level(a) - 128) < abs(pp.median_level(img) - 128)  # moved toward mid-grey ...
    assert abs(pp.median_level(full) - 128) <= 1 < abs(pp.median_level(a) - 128)  # ... but not all the way


def test_none_leaves_the_image_alone_and_an_unknown_kind_is_a_model_error():
    img = textured(0, 90)
    assert pp.normalize_image(img, "none") is img
    with pytest.raises(ModelError, match="input_normalization 'hist'"):
        pp.normalize_image(img, "hist")


def test_the_pipeline_normalizes_when_the_metadata_says_so():
    dark = textured(5, 50)
    on = Perception(META, PerceptionConfig(), SPEC).preprocess(dark)[0, ..., 0]
    off = Perception(dataclasses.replace(META, input_normalization="none"), PerceptionConfig(), SPEC)
    assert np.array_equal(off.preprocess(dark)[0, ..., 0], dark)
    assert np.array_equal(on, pp.normalize_image(dark, "median-gamma"))
    assert abs(pp.median_level(on) - 128) <= 1


def test_metadata_reads_the_normalization_and_refuses_an_unknown_one(tmp_path):
    model = tmp_path / "m.tflite"
    model.write_bytes(b"")
    side = tmp_path / "m.json"
    side.write_text(json.dumps({"input_normalization": "median-gamma"}))
    assert load_metadata(model).input_normalization == "median-gamma"
    side.write_text(json.dumps({"input_normalization": "median-gamma-half"}))
    assert load_metadata(model).input_normalization == "median-gamma-half"
    side.write_text(json.dumps({}))
    assert load_metadata(model).input_normalization == "none"  # every model before round 21
    side.write_text(json.dumps({"input_normalization": "equalize"}))
    with pytest.raises(ModelError, match="input_normalization 'equalize' must be one of none, median-gamma"):
        load_metadata(model)
