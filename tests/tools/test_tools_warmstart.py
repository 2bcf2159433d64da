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


def test_unequalize_gives_back_the_trained_weights() -> None:
    """equalize -> undo with the factors it reports is the identity on the weights (not only the function)."""
    from tools.model.equalize import equalize_concat_ranges, undo_equalization
    from tools.model.unet import build_unet, preset

    model = build_unet(preset("paper", height=64, width=64, alpha=0.1), seed=3)
    trained = [w.copy() for w in model.get_weights()]
    images = np.random.default_rng(2).random((2, 64, 64, 1), dtype=np.float32)
    factors = equalize_concat_ranges(model, images)
    assert factors and any(abs(k - 1.0) > 0.05 for k in factors.values())  # it did rescale
    moved = max(float(np.abs(a - b).max()) for a, b in zip(model.get_weights(), trained, strict=True))
    assert moved > 1e-3
    undo_equalization(model, factors)
    for got, want in zip(model.get_weights(), trained, strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-7)  # factors carry 6 digits


def test_unequalize_reads_the_factors_beside_the_tflite(tmp_path: Path) -> None:
    """`--unequalize` changes the weights of the stages the metadata names, never the function."""
    meta = json.loads(SHIPPED.with_suffix(".json").read_text())
    factors = meta["extra"]["concat_range_equalization"]
    alpha = str(meta["extra"]["architecture"]["alpha"])
    plain, raw = tmp_path / "plain.keras", tmp_path / "raw.keras"
    assert model_main(["warmstart", str(SHIPPED), "--out", str(plain), "--alpha", alpha]) == 0
    assert model_main(["warmstart", str(SHIPPED), "--out", str(raw), "--alpha", alpha, "--unequalize"]) == 0
    a = tf.keras.models.load_model(plain, compile=False)
    b = tf.keras.models.load_model(raw, compile=False)
    for tag, k in factors.items():
        ka, kb = a.get_layer(f"{tag}_tconv").get_weights()[0], b.get_layer(f"{tag}_tconv").get_weights()[0]
        np.testing.assert_allclose(kb, ka * k, rtol=1e-5)
    image = np.random.default_rng(4).random((1, 512, 512, 1), dtype=np.float32)
    assert np.abs(a.predict(image, verbose=0) - b.predict(image, verbose=0)).max() < 1e-4


def test_average_of_two_models(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """W = 0 gives A, W = 1 gives B, W = 0.25 the linear mix; models that do not match are refused."""
    from tools.model.unet import build_unet, preset

    spec = preset("paper", height=32, width=32, alpha=0.1)
    paths = []
    for seed in (1, 2):
        paths.append(tmp_path / f"m{seed}.keras")
        build_unet(spec, seed=seed).save(paths[-1])
    a, b = (tf.keras.models.load_model(p, compile=False).get_weights() for p in paths)
    record = {"architecture": {"alpha": 0.1}, "data": ["d"], "training": {"lr": 1e-4}, "metrics": {"x": 1}}
    (tmp_path / "m2.train.json").write_text(json.dumps(record))
    for weight in ("0", "1", "0.25"):
        out = tmp_path / f"avg{weight}.keras"
        assert (
            model_main(["average", str(paths[0]), str(paths[1]), "--weight", weight, "--out", str(out)]) == 0
        )
        got = tf.keras.models.load_model(out, compile=False).get_weights()
        w = float(weight)
        for g, x, y in zip(got, a, b, strict=True):
            np.testing.assert_allclose(g, (1 - w) * x + w * y, rtol=1e-6, atol=1e-7)
        side = json.loads((tmp_path / f"avg{weight}.train.json").read_text())  # what convert records
        assert side["architecture"] == record["architecture"] and side["metrics"] == {}
        assert side["training"]["weight_average"]["weight_of_second"] == w
        assert side["training"]["weight_average"]["second_training"] == record["training"]
    capsys.readouterr()
    other = tmp_path / "wide.keras"
    build_unet(preset("paper", multiplier=1.5, height=32, width=32, alpha=0.1), seed=1).save(other)
    assert (
        model_main(
            ["average", str(paths[0]), str(other), "--weight", "0.5", "--out", str(tmp_path / "x.keras")]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert err.startswith("average: error:") and "shapes differ" in err and err.count("\n") == 1
    assert (
        model_main(
            ["average", str(paths[0]), str(paths[1]), "--weight", "1.5", "--out", str(tmp_path / "y.keras")]
        )
        == 2
    )
    assert "--weight" in capsys.readouterr().err


def test_rebalance_keeps_the_function_and_evens_the_decoder(tmp_path: Path) -> None:
    """The shipped model's transpose convs are far smaller than a fresh network's and its conv1
    halves far larger (piled-up equalization); `--rebalance` makes both the same multiple of fresh."""
    from tools.model.equalize import balance_factors, rms
    from tools.model.unet import build_unet, preset

    alpha = json.loads(SHIPPED.with_suffix(".json").read_text())["extra"]["architecture"]["alpha"]
    fresh = build_unet(preset("paper", alpha=alpha), seed=0)
    before = warm_model(SHIPPED, "paper", alpha)
    assert min(balance_factors(before, fresh).values()) < 0.1  # lopsided: tconvs to grow 10x or more
    out = tmp_path / "bal.keras"
    assert (
        model_main(["warmstart", str(SHIPPED), "--out", str(out), "--alpha", str(alpha), "--rebalance"]) == 0
    )
    after = tf.keras.models.load_model(out, compile=False)
    for k in balance_factors(after, fresh).values():
        assert k == pytest.approx(1.0, rel=1e-3)
    for tag in ("up0", "up1", "up2", "up3"):
        t, t0 = (m.get_layer(f"{tag}_tconv").get_weights()[0] for m in (after, fresh))
        n = t.shape[2]
        c, c0 = (m.get_layer(f"{tag}_conv1").get_weights()[0][:, :, :n] for m in (after, fresh))
        assert rms(t) / rms(t0) == pytest.approx(rms(c) / rms(c0), rel=1e-3)
    image = np.random.default_rng(5).random((1, 512, 512, 1), dtype=np.float32)
    assert np.abs(after.predict(image, verbose=0) - before.predict(image, verbose=0)).max() < 1e-4
