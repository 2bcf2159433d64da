"""Edges of the perception functions, written to kill the mutants that survived (docs/testing.md):
boundary values of thresholds, kernel and history sizes, square sides, dtypes and messages."""

from __future__ import annotations

import dataclasses
import re
import time

import numpy as np
import pytest

from payload.config import PerceptionConfig
from payload.errors import ConfigError, ModelError
from payload.model.backend import InferenceResult, TensorSpec
from payload.model.metadata import ModelMetadata
from payload.perception.e1 import box_blur_unsafe
from payload.perception.landing import clearance_px_from_metres
from payload.perception.masks import resolve_thresholds
from payload.perception.pipeline import Perception, settings_from_config, square_side_mask_px
from payload.perception.probabilities import safe_danger
from payload.perception.verdict import central_square

SIZE = 32
SPEC = TensorSpec("image", (1, SIZE, SIZE, 1), np.dtype(np.uint8), 1 / 255, 0)
META = ModelMetadata(input_height=SIZE, input_width=SIZE, theta_safe=0.7, theta_danger=0.2)


def settings(**cfg):
    return settings_from_config(PerceptionConfig(**cfg), META)


# --- thresholds ---------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("cfg", "expected"),
    [
        ({}, (0.7, 0.2)),  # both from the model
        ({"theta_safe": 0.0}, (0.0, 1.0)),  # 0 is a value, not "unset"
        ({"theta_danger": 0.0}, (0.7, 0.0)),  # θd alone: θs from the model's θs
        ({"theta_danger": 0.5}, (0.7, 0.5)),
        ({"theta_safe": 1.0, "theta_danger": 0.0}, (1.0, 0.0)),
    ],
)
def test_configured_thresholds_and_their_defaults(cfg, expected):
    s = settings(**cfg)
    assert (s.theta_safe, s.theta_danger) == pytest.approx(expected)


def test_resolve_thresholds_edges_and_messages():
    assert resolve_thresholds(-1, -1) == (0.5, 0.5)  # the paper's default without a model value
    assert resolve_thresholds(0.0, -1) == (0.0, 1.0)
    assert resolve_thresholds(0.7, 0.0) == (0.7, 0.0)
    assert resolve_thresholds(1.0, 1.0) == (1.0, 1.0)
    # the user's one error line names the setting by its config key
    with pytest.raises(ConfigError, match=r"^theta_safe: 1.5 is outside \[0, 1\]$"):
        resolve_thresholds(1.5, -1)
    with pytest.raises(ConfigError, match=r"^theta_danger: 1.01 is outside \[0, 1\]$"):
        resolve_thresholds(0.5, 1.01)


@pytest.mark.parametrize(("ts", "td"), [(0.0, 1.0), (1.0, 0.0)])
def test_metadata_thresholds_at_the_ends_of_the_range_are_accepted(ts, td):
    s = settings_from_config(PerceptionConfig(), dataclasses.replace(META, theta_safe=ts, theta_danger=td))
    assert (s.theta_safe, s.theta_danger) == (ts, td)


@pytest.mark.parametrize("name", ["theta_safe", "theta_danger"])
def test_bad_metadata_threshold_names_itself(name):
    with pytest.raises(ModelError, match=f"model metadata {name}:"):
        settings_from_config(PerceptionConfig(), dataclasses.replace(META, **{name: 1.2}))


def test_smallest_e1_kernel_and_e2_history_from_metadata_are_accepted():
    s = settings_from_config(PerceptionConfig(), dataclasses.replace(META, e1_kernel=1, e2_history=1))
    assert (s.e1_kernel, s.e2_history) == (1, 1)


def test_square_and_e1_threshold_are_carried_into_the_settings():
    s = settings(square=0.5, e1_threshold=0.3, e1=False, e2=False)
    assert (s.square, s.e1_threshold, s.e1, s.e2) == (0.5, 0.3, False, False)


# --- E1 ---------------------------------------------------------------------------------------
def test_e1_default_kernel_is_15():
    mask = np.zeros((40, 40), bool)
    mask[20, 20] = True
    assert np.array_equal(box_blur_unsafe(mask, threshold=0.0), box_blur_unsafe(mask, 15, 0.0))
    assert box_blur_unsafe(mask, threshold=0.0).sum() == 15 * 15


def test_e1_counts_beyond_255_do_not_saturate():
    """A 17 x 17 box holds 289 pixels: counting in 8 bits would saturate at 255 and miss this one."""
    box = np.zeros(17 * 17, bool)
    box[:261] = True  # 261 of the 289 > 0.9 * 289 = 260.1; the box's centre (index 144) is unsafe
    mask = np.zeros((33, 33), bool)
    mask[8:25, 8:25] = box.reshape(17, 17)
    mask[16, 16] = False
    mask[24, 24] = True  # the centre's place moved: still 261
    assert mask[8:25, 8:25].sum() == 261 and box_blur_unsafe(mask, 17, 0.9)[16, 16]
    mask[24, 24] = False  # 260: not more than 260.1
    assert not box_blur_unsafe(mask, 17, 0.9)[16, 16]


def test_e1_threshold_reaches_the_blur():
    """E1 5 x 5: one unsafe pixel is 4 % of a box; threshold 0 (dilation) rejects its 25 neighbours,
    the default 0.1 does not."""
    p_safe = np.full((SIZE, SIZE), 0.9, np.float32)
    p_safe[16, 16] = 0.1
    probs = np.stack([1 - p_safe, p_safe], axis=-1)
    result = InferenceResult({"probs": probs[None]}, probs, 0.0)
    meta = dataclasses.replace(META, e1_kernel=5, theta_safe=0.5, theta_danger=0.5)
    dilate = Perception(meta, PerceptionConfig(e1_threshold=0.0, e2=False), SPEC)
    default = Perception(meta, PerceptionConfig(e2=False), SPEC)
    assert dilate.decide(result, 0, (SIZE, SIZE)).unsafe_mask.sum() == 25
    assert default.decide(result, 0, (SIZE, SIZE)).unsafe_mask.sum() == 1


# --- square -------------------------------------------------------------------------------------
def test_square_side_fraction_or_source_pixels():
    assert square_side_mask_px(1.0, 0.5) == 1.0  # 1 is the whole shorter side (a fraction)
    assert square_side_mask_px(2.0, 1.0) == 2.0  # above 1: source pixels
    assert square_side_mask_px(2.0, 0.25) == 1.0  # never below one mask pixel
    assert square_side_mask_px(1.5, 1.0) == 1.5


def test_central_square_edges():
    assert central_square((10, 20), 1.0) == (0, 10, 5, 15)
    assert central_square((10, 20), 2) == (4, 6, 9, 11)  # 2 pixels, not twice the side
    with pytest.raises(ValueError, match="central square side 0 must be > 0"):
        central_square((10, 10), 0)


# --- probabilities ------------------------------------------------------------------------------
def test_planes_are_float32_whatever_the_output_dtype():
    s, d = safe_danger(np.full((2, 2, 2), 0.5, np.float64), ModelMetadata())
    assert s.dtype == np.float32 and d.dtype == np.float32


def test_logistic_head_of_the_danger_class():
    p = np.full((2, 2, 1), 0.8, np.float32)
    s, d = safe_danger(p, ModelMetadata(classes=("danger",), safe_class="safe"))
    assert s[0, 0] == pytest.approx(0.2) and d[0, 0] == pytest.approx(0.8)


def test_logistic_metadata_error_explains_the_rule():
    with pytest.raises(ModelError, match="a logistic head needs exactly one class name"):
        safe_danger(np.zeros((2, 2, 1), np.float32), ModelMetadata())


def test_multi_label_danger_is_clipped_to_one():
    p = np.zeros((1, 1, 3), np.float32)
    p[..., :] = (0.9, 0.1, 0.9)  # sigmoid-style scores need not sum to 1
    s, d = safe_danger(p, ModelMetadata(classes=("rock", "safe", "water")))
    assert s[0, 0] == pytest.approx(0.1) and d[0, 0] == 1.0


# --- clearance ----------------------------------------------------------------------------------
def test_clearance_from_metres_small_values_and_errors():
    assert clearance_px_from_metres(1.0, 0.5, 500.0) == 1000.0
    assert clearance_px_from_metres(1.0, 10.0, 0.5) == 0.05
    for dist, f in ((0.0, 500.0), (10.0, 0.0)):
        with pytest.raises(ValueError, match="must be > 0"):
            clearance_px_from_metres(1.0, dist, f)


# --- Perception housekeeping --------------------------------------------------------------------
def test_geometry_is_cached_per_frame_shape():
    p = Perception(META, PerceptionConfig(), SPEC)
    assert p.geometry((480, 640, 3)) is p.geometry((480, 640))
    assert p.geometry((480, 640)) is not p.geometry((480, 600))


def test_timings_are_milliseconds_within_the_call():
    p = Perception(META, PerceptionConfig(), SPEC)
    probs = np.full((SIZE, SIZE, 2), 0.5, np.float32)
    t0 = time.perf_counter()
    d = p.decide(InferenceResult({"probs": probs[None]}, probs, 0.0), 0.0, (SIZE, SIZE))
    wall_ms = (time.perf_counter() - t0) * 1e3
    assert d.timings_ms["preprocess"] == 0.0  # nothing preprocessed yet
    stages = [d.timings_ms[k] for k in ("postprocess", "e1", "e2", "verdict", "landing")]
    assert all(0.0 <= v <= wall_ms for v in stages) and sum(stages) <= wall_ms


@pytest.mark.parametrize(
    ("frame", "shown"),
    [([[1, 2], [3, 4]], "list"), (np.zeros((1, 4, 4, 3), np.uint8), "(1, 4, 4, 3)"), (np.zeros(5), "(5,)")],
)
def test_preprocess_refuses_what_is_not_an_image_by_name(frame, shown):
    from payload.errors import InputError

    p = Perception(META, PerceptionConfig(), SPEC)
    with pytest.raises(
        InputError, match=rf"frame must be an HxW or HxWxC image array, got {re.escape(shown)}$"
    ):
        p.preprocess(frame)


def test_preprocess_takes_gray_frames_and_times_itself():
    p = Perception(META, PerceptionConfig(), SPEC)
    t0 = time.perf_counter()
    x = p.preprocess(np.full((48, 64), 200, np.uint8))
    wall_ms = (time.perf_counter() - t0) * 1e3
    assert x.shape == SPEC.shape and np.all(x == 200)
    assert 0.0 < p.last_preprocess_ms <= wall_ms


def _result(p_safe):
    probs = np.stack([1 - p_safe, p_safe], axis=-1).astype(np.float32)
    return InferenceResult({"probs": probs[None]}, probs, 0.0)


def test_decision_reports_its_inputs_and_counts_frames():
    p = Perception(META, PerceptionConfig(e1=False, e2=False), SPEC)
    plane = np.full((SIZE, SIZE), 0.9, np.float32)
    plane[:, :8] = 0.1  # a quarter unsafe; the central square (8 of 32) is untouched
    p.preprocess(np.zeros((SIZE, SIZE), np.uint8))
    ds = [p.decide(_result(plane), i, (SIZE, SIZE)) for i in range(3)]
    assert [d.index for d in ds] == [0, 1, 2]
    assert ds[0].timings_ms["preprocess"] == p.last_preprocess_ms
    assert p.decide(_result(plane), 3, (SIZE, SIZE), preprocess_ms=12.5).timings_ms["preprocess"] == 12.5
    assert ds[0].safe_fraction == 1.0
    assert np.array_equal(ds[0].p_safe, plane) and np.array_equal(ds[0].p_danger, 1 - plane)
    left_half_unsafe = np.where(np.arange(SIZE) < 16, 0.1, 0.9).astype(np.float32)[None, :].repeat(SIZE, 0)
    half = p.decide(_result(left_half_unsafe), 4, (SIZE, SIZE))
    assert half.safe_fraction == 0.5 and not half.square_safe  # a tie is unsafe


def test_zero_clearance_accepts_a_lone_safe_pixel_even_when_upsampling():
    """min_clearance_px = 0: a single safe mask pixel is a landing pixel, also when the source frame is
    smaller than the mask (each source pixel spans two mask pixels)."""
    plane = np.full((SIZE, SIZE), 0.1, np.float32)
    plane[10, 20] = 0.9
    p = Perception(META, PerceptionConfig(e1=False, e2=False, min_clearance_px=0.0, hysteresis_px=0.0), SPEC)
    d = p.decide(_result(plane), 0.0, (16, 16))
    assert d.landing_px is not None


class _TickClock:
    """A perf_counter that advances exactly 1 s per reading: stage timings become exact counts."""

    def __init__(self) -> None:
        self.t = 100.0

    def perf_counter(self) -> float:
        self.t += 1.0
        return self.t


def test_stage_timings_are_milliseconds_of_the_stage(monkeypatch):
    from payload.perception import pipeline

    monkeypatch.setattr(pipeline, "time", _TickClock())
    ev = pipeline.SiteEvaluator(settings())
    timings: dict[str, float] = {}
    ones, zeros = np.ones((SIZE, SIZE), np.float32), np.zeros((SIZE, SIZE), np.float32)
    ev.unsafe(ones, zeros, timings)
    assert timings == {"masks": 1000.0, "e1": 1000.0, "e2": 1000.0}  # one tick (1 s) per stage
    p = Perception(META, PerceptionConfig(), SPEC)
    p.preprocess(np.zeros((SIZE, SIZE), np.uint8))
    assert p.last_preprocess_ms == 1000.0


def test_the_site_evaluator_trusts_the_model_unless_told_the_frame_cannot_be():
    from payload.perception.pipeline import SiteEvaluator

    ones, zeros = np.ones((SIZE, SIZE), np.float32), np.zeros((SIZE, SIZE), np.float32)
    assert not SiteEvaluator(settings()).unsafe(ones, zeros).any()  # confidently safe everywhere
    assert SiteEvaluator(settings()).unsafe(ones, zeros, all_unsafe=True).all()


def test_bad_metadata_thresholds_tell_the_user_to_fix_the_model():
    with pytest.raises(
        ModelError, match=r"^model metadata theta_safe: 1.5 is outside \[0, 1\]; fix the model's \.json$"
    ):
        settings_from_config(PerceptionConfig(), dataclasses.replace(META, theta_safe=1.5))


def test_e2_window_size_default_and_refusal():
    from payload.perception.e2 import TemporalHistory

    assert TemporalHistory().n == ModelMetadata().e2_history  # the paper's window, as in the metadata
    with pytest.raises(ValueError, match=r"^E2 history 0 must be >= 1$"):
        TemporalHistory(0)


def test_a_logistic_head_with_two_class_names_is_refused_by_name():
    meta = dataclasses.replace(META, classes=("danger", "safe"))
    with pytest.raises(ModelError, match=r"a logistic head needs exactly one class name$"):
        safe_danger(np.zeros((4, 4, 1), np.float32), meta)


def test_a_square_of_exactly_1_is_the_whole_shorter_side_not_one_source_pixel():
    assert square_side_mask_px(1.0, 4.0) == 1.0  # a fraction: judged as the whole shorter side
    assert square_side_mask_px(1.5, 4.0) == 6.0  # source pixels, scaled to the mask


def test_a_frame_size_change_is_caught_without_the_frame_itself():
    """validate passes only the frame's shape: the gate still sees the size change."""
    p = Perception(META, PerceptionConfig(e1=False, e2=False), SPEC)
    safe = np.full((SIZE, SIZE), 0.9, np.float32)
    assert p.decide(_result(safe), 0.0, (SIZE, SIZE)).gate_reason == ""
    d = p.decide(_result(safe), 0.1, (2 * SIZE, 2 * SIZE))
    assert d.gate_reason == "frame size changed" and d.landing_px is None


def test_decision_timings_are_whole_stage_milliseconds_on_a_ticking_clock(monkeypatch):
    from payload.perception import pipeline

    clock = _TickClock()
    monkeypatch.setattr(pipeline, "time", clock)
    p = Perception(META, PerceptionConfig(), SPEC)
    start = clock.t
    d = p.decide(_result(np.full((SIZE, SIZE), 0.9, np.float32)), 0.0, (SIZE, SIZE))
    readings = clock.t - start
    stages = {k: d.timings_ms[k] for k in ("gate", "postprocess", "e1", "e2", "verdict", "landing")}
    for name, ms in stages.items():
        assert ms % 1000.0 == 0.0 and 1000.0 <= ms <= readings * 1000.0, (name, ms)
    assert sum(stages.values()) <= readings * 1000.0


def test_the_hysteresis_is_in_source_pixels():
    """Source frames twice the mask size: hysteresis_px 4 is 2 mask pixels. A second clearing about
    4 mask pixels better than the kept one must take over (it would not with 8 mask pixels)."""
    p = Perception(META, PerceptionConfig(e1=False, e2=False, hysteresis_px=4.0, min_clearance_px=0.0), SPEC)
    yy, xx = np.mgrid[0:SIZE, 0:SIZE]
    small = (yy - 16) ** 2 + (xx - 7) ** 2 <= 9  # clearance about 3.6 mask px, left
    big = (yy - 16) ** 2 + (xx - 22) ** 2 <= 49  # clearance about 7.6 mask px, right
    first = p.decide(_result(np.where(small, 0.9, 0.1).astype(np.float32)), 0.0, (2 * SIZE, 2 * SIZE))
    assert first.landing_px[0] < SIZE  # the only clearing: left half of the 64 px source
    second = p.decide(_result(np.where(small | big, 0.9, 0.1).astype(np.float32)), 0.1, (2 * SIZE, 2 * SIZE))
    assert second.landing_px[0] > SIZE  # 4 mask px better than the kept pixel: beyond 2 mask px
