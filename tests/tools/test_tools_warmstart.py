"""Warm start: float weights recovered from the shipped full-integer U-Net give a Keras model that
computes what the .tflite computes (LiteRT BUILTIN_REF is the reference)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

tf = pytest.importorskip("tensorflow")
litert = pytest.importorskip("ai_edge_litert.interpreter")

from tools.model.__main__ import main as model_main  # noqa: E402
from tools.model.warmstart import warm_model  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
SHIPPED = REPO / "models" / "landing_unet.tflite"


def _tflite_safe(path: Path, image: np.ndarray) -> np.ndarray:
    it = litert.Interpreter(str(path), experimental_op_resolver_type=litert.OpResolverType.BUILTIN_REF)
    it.allocate_tensors()
    it.set_tensor(it.get_input_details()[0]["index"], image[None, :, :, None])
    it.invoke()
    out = it.get_tensor(it.get_output_details()[0]["index"])[0]
    q = it.get_output_details()[0]["quantization"]
    return (out[..., 1].astype(np.float32) - q[1]) * q[0]


def test_recovered_shipped_model_computes_what_the_tflite_computes() -> None:
    meta = json.loads(SHIPPED.with_suffix(".json").read_text())
    alpha = meta["extra"]["architecture"]["alpha"]
    frame = cv2.VideoCapture(str(REPO / "payload" / "data" / "sample.mp4")).read()[1]
    gray = cv2.resize(cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY), (512, 512), interpolation=cv2.INTER_AREA)
    keras_safe = warm_model(SHIPPED, "paper", alpha).predict(gray[None, :, :, None] / 255.0, verbose=0)[
        0, ..., 1
    ]
    ref = _tflite_safe(SHIPPED, gray)
    # the recovered float network agrees with the int8 one as well as the converter measured the
    # trained float model to agree with it (a mis-mapped weight would drop this towards 0.5)
    int8_vs_float = meta["extra"]["checks"]["test_split"]["int8_vs_float"]
    assert ((keras_safe > 0.5) == (ref > 0.5)).mean() > int8_vs_float - 0.05


def test_a_model_of_another_preset_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    fixture = REPO / "tests" / "fixtures" / "models" / "unet_3stage.tflite"
    assert (
        model_main(["warmstart", str(fixture), "--out", str(tmp_path / "x.keras"), "--preset", "paper"]) == 2
    )
    assert "convolutions" in capsys.readouterr().err
