"""The model's metadata drives the pipeline: normalization, class order, θs/θd, E1 kernel, E2 history.

Precedence, lowest first: built-in defaults < model metadata < config file < --set / dedicated flags.
A config key left at its "from the model" value (θs/θd negative, e1_kernel/e2_history 0) takes the
metadata's; anything the user set wins. Unusual metadata (the paper's /255/255 input, E1 3 / E2 2,
swapped class order) must change what the pipeline does, not only what it reports.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from payload.config import PerceptionConfig, load_config
from payload.errors import ConfigError, ModelError
from payload.model.backend import InferenceResult, TensorSpec
from payload.model.metadata import ModelMetadata
from payload.perception.pipeline import Perception

SIZE = 32
SPEC = TensorSpec("image", (1, SIZE, SIZE, 1), np.dtype(np.uint8), 1 / 255, 0)
META = ModelMetadata(input_height=SIZE, input_width=SIZE, theta_safe=0.5, theta_danger=0.5)
NO_LANDING = dict(min_clearance_px=0.0, hysteresis_px=0.0)


def result(p_safe: np.ndarray, classes: tuple[str, ...] = ("danger", "safe")) -> InferenceResult:
    planes = {"safe": p_safe, "danger": 1.0 - p_safe}
    probs = np.stack([planes[c] for c in classes], axis=-1).astype(np.float32)
    return InferenceResult({"probs": probs[None]}, probs, 0.0)


def one_unsafe_pixel() -> np.ndarray:
    p = np.full((SIZE, SIZE), 0.9, np.float32)
    p[16, 16] = 0.1
    return p


def test_e1_kernel_comes_from_the_metadata():
    """E1 3 x 3 (threshold 0): one unsafe pixel makes exactly its 3 x 3 box unsafe, not 15 x 15."""
    meta = dataclasses.replace(META, e1_kernel=3)
    p = Perception(meta, PerceptionConfig(e1_threshold=0.0, e2=False, **NO_LANDING), SPEC)
    assert p.settings.e1_kernel == 3
    unsafe = p.decide(result(one_unsafe_pixel()), 0.0, (SIZE, SIZE)).unsafe_mask
    assert unsafe.sum() == 9 and unsafe[15:18, 15:18].all()


def test_e2_history_comes_from_the_metadata():
    """E2 2 frames: an unsafe pixel is remembered in the next frame only."""
    meta = dataclasses.replace(META, e2_history=2)
    p = Perception(meta, PerceptionConfig(e1=False, **NO_LANDING), SPEC)
    assert p.settings.e2_history == 2
    clear = np.full((SIZE, SIZE), 0.9, np.float32)
    seen = [p.decide(result(f), i, (SIZE, SIZE)).unsafe_mask[16, 16]
            for i, f in enumerate([one_unsafe_pixel(), clear, clear, clear])]  # fmt: skip
    assert seen == [True, True, False, False]


def test_metadata_without_e1_e2_gives_the_paper_defaults():
    p = Perception(ModelMetadata(input_height=SIZE, input_width=SIZE), PerceptionConfig(), SPEC)
    assert (p.settings.e1_kernel, p.settings.e2_history) == (15, 5)


def test_config_file_beats_metadata_and_set_beats_the_file(tmp_path):
    meta = dataclasses.replace(META, e1_kernel=3, e2_history=2, theta_safe=0.7, theta_danger=0.2)
    conf = tmp_path / "p.toml"
    conf.write_text("[perception]\ne1_kernel = 7\ne2_history = 4\n")
    from_file = load_config(conf).perception
    s = Perception(meta, from_file, SPEC).settings
    assert (s.e1_kernel, s.e2_history, s.theta_safe, s.theta_danger) == (7, 4, 0.7, 0.2)
    cli = load_config(conf, [("perception.e1_kernel", "9"), ("perception.theta_safe", "0.6")]).perception
    s = Perception(meta, cli, SPEC).settings
    assert (s.e1_kernel, s.e2_history, s.theta_safe) == (9, 4, 0.6)
    assert s.theta_danger == pytest.approx(0.4)  # θs given alone: θd = 1 - θs, not the metadata's
    s = Perception(meta, load_config().perception, SPEC).settings  # nothing set: all from the model
    assert (s.e1_kernel, s.e2_history, s.theta_safe, s.theta_danger) == (3, 2, 0.7, 0.2)


@pytest.mark.parametrize(("field", "value"), [("e1_kernel", 4), ("e1_kernel", 0), ("e2_history", 0),
                                              ("e2_history", -1), ("e1_kernel", 2.5)])  # fmt: skip
def test_bad_metadata_e1_e2_is_a_model_error(field, value):
    meta = dataclasses.replace(META, **{field: value})
    with pytest.raises(ModelError, match=f"model metadata {field}"):
        Perception(meta, PerceptionConfig(), SPEC)


def test_bad_configured_e1_e2_is_a_config_error():
    with pytest.raises(ConfigError, match="e1_kernel"):
        Perception(META, PerceptionConfig(e1_kernel=4), SPEC)
    with pytest.raises(ConfigError, match="e2_history"):
        Perception(META, PerceptionConfig(e2_history=-1), SPEC)


@pytest.mark.parametrize("key", ["ample_clearance_px", "ample_clearance_m", "hold_target_s"])
@pytest.mark.parametrize("value", [-1.0, float("nan")])
def test_a_negative_or_nan_ample_clearance_or_hold_time_is_a_config_error(key, value):
    with pytest.raises(ConfigError, match=rf"perception\.{key}: .* must be >= 0 \(0: off\)"):
        Perception(META, PerceptionConfig(**{key: value}), SPEC)


def test_the_papers_double_255_normalization_reaches_the_model_input():
    """Input scaled by 1/255 twice: real = pixel / 65025, quantized with the tensor's 1/255 scale."""
    meta = dataclasses.replace(META, input_scale=1 / 255 / 255)
    p = Perception(meta, PerceptionConfig(), SPEC)
    # pixel/255 in input quanta, rounded: 0 -> 0, 100 -> 0.39 -> 0, 127 -> 0.498 -> 0, 128 -> 0.502 -> 1
    assert p.lut[[0, 100, 127, 128, 255]].tolist() == [0, 0, 0, 1, 1]
    default = Perception(META, PerceptionConfig(), SPEC)
    assert default.lut[[0, 100, 128, 255]].tolist() == [0, 100, 128, 255]
    x = p.preprocess(np.full((SIZE, SIZE, 3), 200, np.uint8))
    assert x.shape == SPEC.shape and np.all(x == 1)


def test_input_offset_from_the_metadata():
    """Zero-centred training input (pixel/127.5 - 1) on an int8 tensor with scale 1/128, zero point 0."""
    meta = dataclasses.replace(META, input_scale=1 / 127.5, input_offset=-1.0)
    spec = dataclasses.replace(SPEC, dtype=np.dtype(np.int8), scale=1 / 128, zero_point=0)
    p = Perception(meta, PerceptionConfig(), spec)
    assert p.lut[[0, 255]].tolist() == [-128, 127] and p.lut[128] == 1  # 128/127.5 - 1 = 0.0039 -> 0.5 -> 1


def test_swapped_class_order_reads_the_safe_channel_from_the_metadata():
    meta = dataclasses.replace(META, classes=("safe", "danger"))
    p = Perception(meta, PerceptionConfig(e1=False, e2=False, **NO_LANDING), SPEC)
    d = p.decide(result(one_unsafe_pixel(), classes=("safe", "danger")), 0.0, (SIZE, SIZE))
    assert d.unsafe_mask.sum() == 1 and d.unsafe_mask[16, 16] and d.square_safe
    wrong = Perception(META, PerceptionConfig(e1=False, e2=False, **NO_LANDING), SPEC)  # danger, safe
    d = wrong.decide(result(one_unsafe_pixel(), classes=("safe", "danger")), 0.0, (SIZE, SIZE))
    assert d.unsafe_mask.sum() == SIZE * SIZE - 1  # the same output read with the other order


def test_three_class_metadata_sums_the_non_safe_classes():
    meta = dataclasses.replace(META, classes=("water", "safe", "building"))
    p = Perception(meta, PerceptionConfig(e1=False, e2=False, **NO_LANDING), SPEC)
    probs = np.zeros((SIZE, SIZE, 3), np.float32)
    probs[..., 1] = 0.6
    probs[..., 0] = probs[..., 2] = 0.2
    probs[5, 5] = (0.3, 0.4, 0.3)  # P(safe) 0.4 < θs, P(danger) 0.6 >= θd
    d = p.decide(InferenceResult({"probs": probs[None]}, probs, 0.0), 0.0, (SIZE, SIZE))
    assert np.argwhere(d.unsafe_mask).tolist() == [[5, 5]]
    assert d.danger_mask is not None and d.danger_mask[5, 5] and d.danger_mask.sum() == 1


def test_thresholds_from_metadata_change_the_verdict():
    """θs from the metadata decides whether P(safe) = 0.65 counts as safe."""
    plane = np.full((SIZE, SIZE), 0.65, np.float32)
    cfg = PerceptionConfig(e1=False, e2=False, **NO_LANDING)
    lenient = Perception(dataclasses.replace(META, theta_safe=0.6, theta_danger=0.4), cfg, SPEC)
    strict = Perception(dataclasses.replace(META, theta_safe=0.7, theta_danger=0.3), cfg, SPEC)
    assert lenient.decide(result(plane), 0.0, (SIZE, SIZE)).square_safe
    assert not strict.decide(result(plane), 0.0, (SIZE, SIZE)).square_safe


def test_a_held_pixel_replaces_the_previous_frames_pixel_and_is_kept_while_it_has_room():
    """The service passes where its last target now lies (`held_px`); the pipeline keeps it (with
    half the ample room) over the pixel nearest the reference, and the frame's own previous pixel
    (where the camera used to see the target) plays no part."""
    p_safe = np.full((SIZE, SIZE), 0.9, np.float32)
    p_safe[:, :8] = 0.1  # unsafe left band: a pixel at x has room x - 7 (the frame edge caps it)
    cfg = PerceptionConfig(e1=False, e2=False, min_clearance_px=1.0, ample_clearance_px=6.0)
    p = Perception(META, cfg, SPEC)
    nearest = p.decide(result(p_safe), 0.0, (SIZE, SIZE), reference_px=(9.0, 16.0)).landing_px
    assert nearest == (15.0, 16.0)  # the usual rule: nearest the reference with 1.25 x 6 of room
    held = p.decide(result(p_safe), 0.1, (SIZE, SIZE), reference_px=(9.0, 16.0), held_px=(22.0, 16.0))
    assert held.landing_px == (22.0, 16.0)
    no_room = p.decide(result(p_safe), 0.2, (SIZE, SIZE), reference_px=(9.0, 16.0), held_px=(9.0, 3.0))
    assert no_room.landing_px == nearest


def test_a_ground_view_registers_the_e2_window_in_source_pixels():
    """The service passes each frame's source pixel -> ground homography; a hazard seen once stays
    on its ground point. Source frames twice the model's size: the view is composed with the crop."""
    p = Perception(META, PerceptionConfig(e1=False, **NO_LANDING), SPEC)

    def view(east_m: float) -> np.ndarray:  # 0.1 m per source pixel, the camera `east_m` along u
        return np.array([[0.1, 0.0, east_m], [0.0, 0.1, 0.0], [0.0, 0.0, 1.0]])

    clear = np.full((SIZE, SIZE), 0.9, np.float32)
    first = p.decide(result(one_unsafe_pixel()), 0.0, (2 * SIZE, 2 * SIZE), ground_view=view(0.0))
    assert np.argwhere(first.unsafe_mask).tolist() == [[16, 16]]
    moved = p.decide(result(clear), 0.1, (2 * SIZE, 2 * SIZE), ground_view=view(0.8))
    # 0.8 m = 8 source pixels = 4 mask pixels: the hazard is now 4 mask pixels to the left
    assert np.argwhere(moved.unsafe_mask).tolist() == [[16, 12]]
    still = p.decide(result(clear), 0.2, (2 * SIZE, 2 * SIZE))  # no view: in image coordinates
    assert np.argwhere(still.unsafe_mask).tolist() == [[16, 16]]
