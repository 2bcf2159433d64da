"""Recording `payload validate --json` results in a model's metadata."""

from __future__ import annotations

import json

import pytest

from payload.model.metadata import load_metadata
from tools.model.meta import metadata_for, write_model
from tools.model.unet import preset
from tools.model.validation import attach, main, validation_record

REPORT = {
    "model": "m.tflite",
    "videos": [{"video": "a.mp4", "label": "safe"}, {"video": "b.mp4", "label": "unsafe"}],
    "failed": [],
    "table": {
        "raw": {"v1": 0.5, "v2": 0.5, "best_theta_safe": 0.5},
        "E1+E2": {"v1": 2 / 3, "v2": 0.83333333, "best_theta_safe": 0.6},
    },
}


def test_record_keeps_v1_v2_per_variant():
    rec = validation_record(REPORT, "18 videos")
    assert rec["videos"] == 2 and rec["failed"] == 0 and rec["description"] == "18 videos"
    assert rec["table"]["E1+E2"] == {"v1": 0.6667, "v2": 0.8333, "best_theta_safe": 0.6}


def test_attach_writes_into_the_metadata_and_keeps_the_rest(tmp_path):
    model = tmp_path / "m.tflite"
    write_model(model, b"TFL3", metadata_for(preset("paper"), "m", extra={"command": "x"}))
    (tmp_path / "r.json").write_text(json.dumps(REPORT))
    attach(model, tmp_path / "r.json")
    meta = load_metadata(model)
    assert meta.extra["validation"]["table"]["raw"]["v1"] == 0.5
    assert meta.extra["command"] == "x" and meta.theta_safe == 0.6


def test_not_a_report_is_a_clear_error(tmp_path, capsys):
    write_model(tmp_path / "m.tflite", b"", metadata_for(preset("paper"), "m"))
    (tmp_path / "r.json").write_text("{}")
    with pytest.raises(ValueError, match="table"):
        validation_record({})
    assert main([str(tmp_path / "m.tflite"), str(tmp_path / "r.json")]) == 2
    assert "payload validate --json" in capsys.readouterr().out
