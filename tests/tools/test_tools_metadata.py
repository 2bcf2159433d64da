"""Metadata writing/reading and the U-Net arithmetic: no TensorFlow needed."""

from __future__ import annotations

import json
import shlex
from dataclasses import replace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from payload.model.metadata import load_metadata
from tools.model.meta import classes_for, command_line, metadata_for, tool_versions, write_model
from tools.model.unet import PRESETS, UNetSpec, conv_macs, count_macs, count_params, preset


def test_metadata_round_trip(tmp_path):
    spec = preset("3stage", height=64, width=96)
    meta = metadata_for(spec, "m", extra={"command": "python -m tools.model convert x"})
    write_model(tmp_path / "m.tflite", b"TFL3", meta)
    back = load_metadata(tmp_path / "m.tflite")
    assert back == meta
    assert (back.input_height, back.input_width, back.channels) == (64, 96, 1)
    assert back.input_scale == pytest.approx(1 / 255) and back.input_offset == 0.0
    assert back.classes == ("danger", "safe") and back.safe_index == 1
    assert back.extra["architecture"]["filters"] == [8, 16, 32]
    # The compiled twin finds the same metadata.
    assert load_metadata(tmp_path / "m_edgetpu.tflite") == meta


def test_logistic_head_has_one_class():
    meta = metadata_for(preset("logistic"), "l")
    assert meta.classes == ("safe",) and meta.safe_index == 0
    assert classes_for(preset("paper")) == ("danger", "safe")


def test_paper_thresholds_and_postprocessing_defaults():
    meta = metadata_for(preset("paper"), "p")
    assert (meta.theta_safe, meta.theta_danger) == (0.6, 0.4)  # the paper's V2 thresholds
    assert (meta.e1_kernel, meta.e2_history) == (15, 5)


def test_tool_versions_names_numpy():
    v = tool_versions()
    assert "numpy" in v and "python" in v


def test_command_line_quotes_for_the_shell():
    cmd = command_line("python -m tools.model convert", ["a b.keras", "--out", "x.tflite"])
    assert shlex.split(cmd)[-3:] == ["a b.keras", "--out", "x.tflite"]


def test_json_is_plain_object(tmp_path):
    write_model(tmp_path / "m.tflite", b"", metadata_for(preset("paper"), "m"))
    raw = json.loads((tmp_path / "m.json").read_text())
    assert raw["classes"] == ["danger", "safe"] and raw["extra"]["architecture"]["bridge"] == 16


def test_paper_preset_matches_the_authors_code():
    spec = PRESETS["paper"]
    assert (spec.height, spec.width, spec.channels, spec.batch_size) == (512, 512, 1, 1)
    assert spec.filters == (8, 16, 32, 64) and spec.bridge == 16 and spec.head == "softmax"
    assert spec.alpha == 0.0  # the author's FixedPReLU kept its zeros initializer
    # 265,682 weights and biases (peers-and-limits §1.2) plus one PReLU alpha per channel: 512.
    alphas = 2 * sum(spec.filters) * 2 + 2 * spec.bridge
    assert count_params(spec) == 265_682 + alphas == 266_194


def test_macs_by_hand_for_one_stage():
    spec = UNetSpec(name="t", height=16, width=16, filters=(4,), bridge=2)
    expected = (
        conv_macs(16, 16, 3, 1, 4)
        + conv_macs(16, 16, 3, 4, 4)  # encoder at 16x16
        + conv_macs(8, 8, 3, 4, 2)
        + conv_macs(8, 8, 3, 2, 2)  # bridge at 8x8
        + 8 * 8 * 9 * 2 * 4  # transpose conv over its 8x8 input
        + conv_macs(16, 16, 3, 8, 4)
        + conv_macs(16, 16, 3, 4, 4)  # decoder after concat
        + conv_macs(16, 16, 1, 4, 2)  # head
    )
    assert count_macs(spec) == expected


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [({"head": "sigmoid"}, "head"), ({"height": 500}, "divisible"), ({"bridge": 0}, "positive")],
)
def test_spec_rejects_bad_values(kwargs, message):
    with pytest.raises(ValueError, match=message):
        UNetSpec(**kwargs)


def test_unknown_preset_names_the_choices():
    with pytest.raises(KeyError, match="paper"):
        preset("nope")


@settings(max_examples=40, deadline=None)
@given(
    stages=st.lists(st.integers(1, 24), min_size=1, max_size=4),
    bridge=st.integers(1, 32),
    scale=st.integers(1, 4),
)
def test_params_and_macs_grow_with_width(stages, bridge, scale):
    size = 16 * 2 ** len(stages)
    spec = UNetSpec(name="h", height=size, width=size, filters=tuple(stages), bridge=bridge)
    wider = spec.widened(scale)
    assert wider.filters == tuple(f * scale for f in stages) and wider.bridge == bridge * scale
    if scale > 1:
        assert count_params(wider) > count_params(spec) and count_macs(wider) > count_macs(spec)
    else:
        assert wider == spec
    # MACs scale with the pixel count: the network is fully convolutional.
    assert count_macs(spec.at_size(2 * size)) == 4 * count_macs(spec)
    assert count_params(spec.at_size(2 * size)) == count_params(spec)
    assert count_params(replace(spec, head="logistic")) == count_params(spec) - stages[0] - 1
