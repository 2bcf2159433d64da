"""Perception end to end on synthetic probability maps, including the paper's post-processing figure."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from payload.config import PerceptionConfig
from payload.errors import ConfigError, ModelError
from payload.model.backend import InferenceResult, TensorSpec
from payload.model.metadata import ModelMetadata
from payload.perception.landing import exact_clearance
from payload.perception.pipeline import Perception

SIZE = 128
SPEC = TensorSpec("image", (1, SIZE, SIZE, 1), np.dtype(np.uint8), 1 / 255, 0)
META = ModelMetadata(input_height=SIZE, input_width=SIZE)


def result_from_p_safe(p_safe: np.ndarray) -> InferenceResult:
    probs = np.stack([1.0 - p_safe, p_safe], axis=-1).astype(np.float32)  # (danger, safe)
    return InferenceResult({"probs": probs[None]}, probs, 0.0)


def perception(**cfg) -> Perception:
    base = dict(theta_safe=0.5, theta_danger=0.5, min_clearance_px=0.0, hysteresis_px=0.0)
    base.update(cfg)
    return Perception(META, PerceptionConfig(**base), SPEC)


def paper_sequence(n: int = 20, density: float = 0.35, seed: int = 3) -> list[np.ndarray]:
    """The figure's situation: a hazard in the central square seen only as sparse unsafe pixels
    (35 % of its pixels) and only in some frames (2 of every 4, starting with the first)."""
    rng = np.random.default_rng(seed)
    frames = []
    for i in range(n):
        p = np.full((SIZE, SIZE), 0.9, np.float32)
        if i % 4 in (0, 1):
            hazard = np.zeros((SIZE, SIZE), bool)
            hazard[48:80, 48:80] = rng.random((32, 32)) < density  # the central square is 48:80
            p[hazard] = 0.1
        frames.append(p)
    return frames


def run(p: Perception, frames: list[np.ndarray], shape=(SIZE, SIZE)) -> list:
    return [p.decide(result_from_p_safe(f), i / 10, shape) for i, f in enumerate(frames)]


def test_post_processing_figure_raw_e1_e2_and_both():
    frames = paper_sequence()
    pred = {}
    combos = [("raw", False, False), ("e1", True, False), ("e2", False, True), ("e1e2", True, True)]
    for name, e1, e2 in combos:
        decisions = run(perception(e1=e1, e2=e2, square=0.25), frames)
        pred[name] = decisions[-1].safety_prediction
    assert pred["raw"] == 1.0  # sparse hazard pixels never win the majority: the site is accepted
    assert pred["e1"] < pred["raw"] and pred["e1"] > 0.0  # E1 alone lowers the prediction
    assert pred["e2"] < pred["raw"] and pred["e2"] > 0.0  # E2 alone lowers the prediction
    assert pred["e1e2"] == 0.0  # together they reject the site in every frame
    # E2 (5 frames): a pixel is unsafe if unsafe in any frame of the window; two hazard frames
    # (35 % each, independent) leave 1 - 0.65**2 = 58 % of the square unsafe, one leaves 35 %.
    # Hazards come in frames 0,1 of every 4, so every window from frame 1 on holds two of them:
    # only frame 0 is judged safe, 1 of 20.
    assert pred == {"raw": 1.0, "e1": 0.5, "e2": 1 / 20, "e1e2": 0.0}


def test_decision_fields_and_source_coordinates():
    p = perception(square=0.25, min_clearance_px=4.0)
    safe = np.full((SIZE, SIZE), 0.9, np.float32)
    safe[:, :64] = 0.1  # left half of the crop dangerous
    shape = (1080, 1920, 3)
    d = p.decide(result_from_p_safe(safe), 1.5, shape)
    assert d.index == 0 and d.timestamp == 1.5
    assert d.unsafe_mask.shape == (SIZE, SIZE) and d.unsafe_mask.dtype == bool
    assert set(d.timings_ms) == {"preprocess", "gate", "postprocess", "e1", "e2", "verdict", "landing"}
    u, v = d.landing_px
    assert 960 < u < 1500 and 0 < v < 1080  # right half of the centre crop 420..1500
    x, y = d.geometry.to_model(u, v)
    assert not d.unsafe_mask[round(y), round(x)]
    assert d.clearance_px >= 4.0
    u0, v0, u1, v1 = d.square_box
    assert (u0 + u1) / 2 == pytest.approx(959.5, abs=3) and (v0 + v1) / 2 == pytest.approx(539.5, abs=3)
    assert u1 - u0 == pytest.approx(0.25 * 1080, abs=9)
    assert p.decide(result_from_p_safe(safe), 1.6, shape).index == 1
    p.reset()
    assert p.decide(result_from_p_safe(safe), 1.7, shape).index == 0


def test_square_in_source_pixels():
    p = perception(square=270.0)  # 270 source px of a 1080-high frame = a quarter of the 128 mask
    d = p.decide(result_from_p_safe(np.full((SIZE, SIZE), 0.9, np.float32)), 0.0, (1080, 1920))
    u0, _, u1, _ = d.square_box
    assert u1 - u0 == pytest.approx(270, abs=9)


def test_nothing_safe_means_no_landing_pixel():
    p = perception()
    d = p.decide(result_from_p_safe(np.full((SIZE, SIZE), 0.2, np.float32)), 0.0, (SIZE, SIZE))
    assert d.landing_px is None and d.clearance_px is None and not d.square_safe
    assert d.safety_prediction == 0.0


def test_min_clearance_argument_overrides_config():
    p = perception(min_clearance_px=1.0)
    f = np.full((SIZE, SIZE), 0.9, np.float32)
    assert p.decide(result_from_p_safe(f), 0, (SIZE, SIZE), min_clearance_px=60.0).landing_px is not None
    assert p.decide(result_from_p_safe(f), 0, (SIZE, SIZE), min_clearance_px=70.0).landing_px is None


def test_hysteresis_holds_the_target_between_similar_sites():
    def clearings(b0: int, b1: int) -> InferenceResult:
        f = np.full((SIZE, SIZE), 0.1, np.float32)
        f[10:60, 10:60] = 0.9  # site A: clearance 25
        f[b0:b1, b0:b1] = 0.9  # site B
        return result_from_p_safe(f)

    first_b, later_b = clearings(70, 118), clearings(68, 120)  # B: clearance 24, then 26
    held = perception(e2=False, e1=False, hysteresis_px=5.0)
    a = held.decide(first_b, 0, (SIZE, SIZE)).landing_px
    assert a[0] < 64  # A is the better site
    assert held.decide(later_b, 1, (SIZE, SIZE)).landing_px == a  # B is better by 1 px < 5: stay
    jumpy = perception(e2=False, e1=False, hysteresis_px=0.0)
    assert jumpy.decide(first_b, 0, (SIZE, SIZE)).landing_px == a
    assert jumpy.decide(later_b, 1, (SIZE, SIZE)).landing_px[0] > 64  # without hysteresis: jump to B


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31), st.floats(0.0, 0.6), st.floats(0.0, 30.0), st.booleans(), st.booleans())
def test_landing_pixel_is_always_safe_after_e1_e2(seed, density, min_clear, e1, e2):
    rng = np.random.default_rng(seed)
    p = perception(e1=e1, e2=e2, min_clearance_px=min_clear)
    shape = (240, 320)
    for i in range(3):
        f = np.where(rng.random((SIZE, SIZE)) < density, 0.1, 0.9).astype(np.float32)
        d = p.decide(result_from_p_safe(f), i, shape)
        if d.landing_px is None:
            continue
        x, y = d.geometry.to_model(*d.landing_px)
        xi, yi = round(float(x)), round(float(y))
        assert abs(x - xi) < 1e-6 and abs(y - yi) < 1e-6  # a mask pixel centre
        safe = ~d.unsafe_mask
        assert safe[yi, xi]
        assert d.clearance_px >= min_clear - 1e-9
        assert d.clearance_px == pytest.approx(
            exact_clearance(safe, xi, yi) / max(d.geometry.sx, d.geometry.sy)
        )


def test_preprocess_shape_dtype_and_values():
    p = perception()
    frame = np.full((720, 1280, 3), 255, np.uint8)
    x = p.preprocess(frame)
    assert x.shape == SPEC.shape and x.dtype == np.uint8 and np.all(x == 255)
    int8 = dataclasses.replace(SPEC, dtype=np.dtype(np.int8), zero_point=-128)
    q = Perception(META, PerceptionConfig(), int8)
    assert np.all(q.preprocess(frame) == 127)


def test_thresholds_from_metadata_by_default():
    meta = dataclasses.replace(META, theta_safe=0.7, theta_danger=0.2)
    p = Perception(meta, PerceptionConfig(), SPEC)
    assert (p.settings.theta_safe, p.settings.theta_danger) == (0.7, 0.2)
    p = Perception(meta, PerceptionConfig(theta_safe=0.6), SPEC)
    assert p.settings.theta_safe == 0.6 and p.settings.theta_danger == pytest.approx(0.4)


def test_bad_model_or_config_is_a_clear_error():
    with pytest.raises(ModelError, match="8-bit"):
        Perception(META, PerceptionConfig(), dataclasses.replace(SPEC, dtype=np.dtype(np.float32)))
    with pytest.raises(ConfigError, match="e1_threshold"):
        Perception(META, PerceptionConfig(e1_threshold=1.5), SPEC)


def test_output_smaller_than_input_maps_back_correctly():
    """A model whose output is half its input resolution: coordinates still land in the source."""
    p = perception(min_clearance_px=0.0)
    half = np.full((SIZE // 2, SIZE // 2), 0.1, np.float32)
    half[:, 40:] = 0.9  # the rightmost 24 of 64 columns are safe
    d = p.decide(result_from_p_safe(half), 0.0, (1080, 1920, 3))
    assert d.unsafe_mask.shape == (64, 64)
    assert (d.geometry.model_w, d.geometry.crop_w) == (64, 1080)
    u, _ = d.landing_px
    assert 420 + 1080 * 40 / 64 < u < 1500  # inside the safe right part of the crop


@pytest.mark.parametrize(("hazards", "rejected"), [(22, False), (23, True)])
def test_default_e1_rejects_a_pixel_when_more_than_a_tenth_of_its_box_is_unsafe(hazards, rejected):
    """The paper's E1 with the shipped defaults (15 x 15 box from the metadata, threshold 0.1):
    22 unsafe pixels of 225 leave the centre safe, 23 (> 22.5) reject it."""
    p = Perception(META, PerceptionConfig(theta_safe=0.5, theta_danger=0.5, e2=False), SPEC)
    f = np.full((SIZE, SIZE), 0.9, np.float32)
    ring = [(57, x) for x in range(57, 72)] + [(71, x) for x in range(57, 72)]  # top and bottom rows
    for y, x in ring[:hazards]:
        f[y, x] = 0.1
    unsafe = p.decide(result_from_p_safe(f), 0.0, (SIZE, SIZE)).unsafe_mask
    assert bool(unsafe[64, 64]) == rejected
