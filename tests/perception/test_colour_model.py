"""A colour (3-channel) model end to end: metadata `channels: 3`, RGB order, both CPU backends alike.

The model is one 1x1 CONV_2D whose output is P(safe) = 0.5 + 0.5 * (R - B) (a logistic-style head:
one uint8 channel at scale 1/256), built without TensorFlow. Red ground is safe, blue ground unsafe:
a pipeline that fed OpenCV's BGR order, or grey, would get the halves swapped or both at 0.5.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from payload.commands.run import check_model
from payload.config import PerceptionConfig
from payload.errors import ModelError
from payload.model.backends import open_backend
from payload.model.metadata import load_metadata
from payload.perception import probabilities
from payload.perception.pipeline import Perception
from tests.model.tflite_builder import TensorSpec, single_op_model

SIDE = 32
W_SCALE = 1 / 127  # uint8 weights, zero point 128: +1, 0, -1 are 255, 128, 1


def write_red_is_safe_model(folder: Path, channels_in_metadata: int = 3) -> Path:
    """red_safe.tflite + .json in `folder` (the JSON's channels as given, to test a wrong one)."""
    s_in = 1 / 255
    model = single_op_model(
        "CONV_2D",
        [
            TensorSpec("rgb", (1, SIDE, SIDE, 3), "uint8", s_in, 0),
            TensorSpec("w", (1, 1, 1, 3), "uint8", W_SCALE, 128, 0, np.array([[[[255, 128, 1]]]])),
            TensorSpec("b", (1,), "int32", s_in * W_SCALE, 0, 0, np.array([round(0.5 / (s_in * W_SCALE))])),
        ],
        [TensorSpec("p_safe", (1, SIDE, SIDE, 1), "uint8", 1 / 256, 0)],
        dict(padding="VALID", stride_h=1, stride_w=1, dilation_h_factor=1, dilation_w_factor=1),
    )
    path = folder / "red_safe.tflite"
    path.write_bytes(model)
    meta = {
        "name": "red_safe",
        "input_height": SIDE,
        "input_width": SIDE,
        "channels": channels_in_metadata,
        "input_scale": s_in,
        "input_offset": 0.0,
        "classes": ["safe"],
        "safe_class": "safe",
        "theta_safe": 0.6,
        "theta_danger": 0.4,
        "e1_kernel": 3,
        "e2_history": 1,
    }
    (folder / "red_safe.json").write_text(json.dumps(meta))
    return path


def red_and_blue_frame() -> np.ndarray:
    """A 64x64 BGR frame (as OpenCV and the cameras give): left half pure red, right half pure blue."""
    frame = np.zeros((64, 64, 3), np.uint8)
    frame[:, :32, 2] = 255
    frame[:, 32:, 0] = 255
    return frame


@pytest.mark.parametrize("kind", ["numpy", "litert"])
def test_a_colour_model_sees_red_as_red(tmp_path: Path, kind: str) -> None:
    path = write_red_is_safe_model(tmp_path)
    meta = load_metadata(path)
    backend = open_backend(path, kind, 1, "")
    try:
        perception = Perception(meta, PerceptionConfig(), backend.input)
        x = perception.preprocess(red_and_blue_frame())
        assert x.shape == (1, SIDE, SIDE, 3)
        p_safe, _ = probabilities.safe_danger(backend.infer(x).probabilities, meta)
    finally:
        backend.close()
    assert p_safe[:, :16].min() > 0.98  # red: 0.5 + 0.5 * (1 - 0)
    assert p_safe[:, 16:].max() < 0.02  # blue: 0.5 + 0.5 * (0 - 1)


def test_the_emulator_is_bit_exact_with_builtin_ref_on_a_colour_model(tmp_path: Path) -> None:
    path = write_red_is_safe_model(tmp_path)
    meta = load_metadata(path)
    rng = np.random.default_rng(3)
    frame = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
    raw = []
    for kind, resolver in (("numpy", "default"), ("litert", "ref")):
        backend = open_backend(path, kind, 1, "", resolver=resolver)
        try:
            x = Perception(meta, PerceptionConfig(), backend.input).preprocess(frame)
            raw.append(next(iter(backend.infer(x).outputs.values())))
        finally:
            backend.close()
    assert np.array_equal(raw[0], raw[1])


def test_a_colour_model_with_grey_metadata_stops_start_up(tmp_path: Path) -> None:
    check_model(write_red_is_safe_model(tmp_path))  # right metadata: accepted
    wrong = write_red_is_safe_model(tmp_path, channels_in_metadata=1)
    with pytest.raises(ModelError, match="has 3 channels but its metadata says channels 1"):
        check_model(wrong)


def test_metadata_channels_must_be_grey_or_rgb(tmp_path: Path) -> None:
    path = write_red_is_safe_model(tmp_path, channels_in_metadata=2)
    with pytest.raises(ModelError, match=r"channels 2 must be 1 \(grey\) or 3 \(RGB\)"):
        load_metadata(path)
