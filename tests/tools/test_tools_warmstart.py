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


def test_a_widened_model_computes_what_the_narrow_one_computes(tmp_path: Path) -> None:
    meta = json.loads(SHIPPED.with_suffix(".json").read_text())
    out = tmp_path / "wide.keras"
    args = ["warmstart", str(SHIPPED), "--out", str(out), "--widen", "1.5"]
    assert model_main([*args, "--alpha", str(meta["extra"]["architecture"]["alpha"])]) == 0
    wide = tf.keras.models.load_model(out, compile=False)
    narrow = warm_model(SHIPPED, "paper", meta["extra"]["architecture"]["alpha"])
    convs = [ly for ly in wide.layers if type(ly).__name__ == "Conv2D"]
    assert [int(ly.kernel.shape[-1]) for ly in convs[:2]] == [12, 12]  # 8 filters * 1.5
    image = np.random.default_rng(1).random((1, 512, 512, 1), dtype=np.float32)
    same = narrow.predict(image, verbose=0)
    got = wide.predict(image, verbose=0)
    assert np.abs(got - same).max() < 1e-4
    # and the added channels are live: their incoming weights are not zero
    assert np.abs(convs[0].kernel.numpy()[..., 8:]).max() > 0


def test_widening_refuses_a_narrower_multiplier(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    args = ["warmstart", str(SHIPPED), "--out", str(tmp_path / "x.keras"), "--widen", "0.5"]
    assert model_main(args) == 2
    assert "--widen" in capsys.readouterr().err


CANDIDATE = REPO / "tools" / "model" / "candidates" / "round8-wide-x1.5.tflite"


def test_a_wide_model_is_recovered_at_its_width(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    meta = json.loads(CANDIDATE.with_suffix(".json").read_text())
    alpha = meta["extra"]["architecture"]["alpha"]
    frame = cv2.VideoCapture(str(REPO / "payload" / "data" / "sample.mp4")).read()[1]
    gray = cv2.resize(cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY), (512, 512), interpolation=cv2.INTER_AREA)
    recovered = warm_model(CANDIDATE, "paper", alpha, width_multiplier=1.5)
    keras_safe = recovered.predict(gray[None, :, :, None] / 255.0, verbose=0)[0, ..., 1]
    ref = _tflite_safe(CANDIDATE, gray)
    int8_vs_float = meta["extra"]["checks"]["test_split"]["int8_vs_float"]
    assert ((keras_safe > 0.5) == (ref > 0.5)).mean() > int8_vs_float - 0.05
    # at the default width its kernels do not fit, and the error names the option
    args = ["warmstart", str(CANDIDATE), "--out", str(tmp_path / "x.keras"), "--alpha", str(alpha)]
    assert model_main(args) == 2
    assert "--width-multiplier" in capsys.readouterr().err
    assert model_main([*args, "--width-multiplier", "1.5"]) == 0
    assert (tmp_path / "x.keras").is_file()


def test_an_unwritable_output_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "missing" / "x.keras"
    assert model_main(["warmstart", str(SHIPPED), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("warmstart: error:") and err.count("\n") == 1 and "Traceback" not in err
