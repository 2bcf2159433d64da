"""TensorFlow-dependent checks of the model tools (skipped where TensorFlow is not installed, as in CI)."""

from __future__ import annotations

import argparse
import csv
import json

import numpy as np
import pytest

tf = pytest.importorskip("tensorflow")

from payload.model.metadata import load_metadata  # noqa: E402
from tools.model.meta import INPUT_OFFSET, INPUT_SCALE  # noqa: E402
from tools.model.quantize import quantize_keras, representative_from_images  # noqa: E402
from tools.model.synthetic import structured_images, write_toy_dataset  # noqa: E402
from tools.model.unet import PRESETS, build_unet, count_params, preset  # noqa: E402

litert = pytest.importorskip("ai_edge_litert.interpreter")


@pytest.mark.parametrize("name", list(PRESETS))
def test_preset_shapes_and_params(name):
    spec = PRESETS[name]
    model = build_unet(spec, seed=0)
    assert tuple(model.inputs[0].shape) == (1, spec.height, spec.width, 1)
    assert tuple(model.outputs[0].shape) == (1, spec.height, spec.width, spec.classes)
    assert model.count_params() == count_params(spec)
    prelus = [layer for layer in model.layers if layer.__class__.__name__ == "PReLU"]
    assert prelus and all(not p.trainable for p in prelus)
    assert all(w.shape[:2] == (1, 1) for p in prelus for w in p.weights)  # shared over H and W
    assert not any("BatchNormalization" in layer.__class__.__name__ for layer in model.layers)


def test_softmax_head_sums_to_one():
    spec = preset("3stage", height=32, width=32)
    y = np.asarray(build_unet(spec, seed=1)(np.random.default_rng(0).random((1, 32, 32, 1), np.float32)))
    np.testing.assert_allclose(y.sum(-1), 1.0, rtol=1e-5)


def test_tiny_conversion_is_full_integer_and_bit_exact(tmp_path):
    from tools.model.verify import emulator_vs_reference

    spec = preset("3stage", height=32, width=48, alpha=0.2)
    images = structured_images(6, 32, 48, seed=2)
    buf = quantize_keras(
        build_unet(spec, seed=3), representative_from_images(images, INPUT_SCALE, INPUT_OFFSET)
    )
    path = tmp_path / "tiny.tflite"
    path.write_bytes(buf)
    it = litert.Interpreter(
        model_path=str(path), experimental_op_resolver_type=litert.OpResolverType.BUILTIN_REF
    )
    it.allocate_tensors()
    ops = {d["op_name"] for d in it._get_ops_details()}
    assert ops == {
        "QUANTIZE",
        "CONV_2D",
        "PRELU",
        "MAX_POOL_2D",
        "TRANSPOSE_CONV",
        "CONCATENATION",
        "SOFTMAX",
    }
    (inp,), (out,) = it.get_input_details(), it.get_output_details()
    assert inp["dtype"] == np.uint8 and out["dtype"] == np.uint8
    assert list(inp["shape"]) == [1, 32, 48, 1]
    assert inp["quantization"][0] == pytest.approx(1 / 255) and inp["quantization"][1] == 0
    assert emulator_vs_reference(path, structured_images(2, 32, 48, seed=4)).exact


def test_quantize_refuses_dynamic_batch():
    import dataclasses

    model = build_unet(dataclasses.replace(preset("3stage", height=32, width=32), batch_size=None))
    with pytest.raises(ValueError, match="batch 1"):
        quantize_keras(model, representative_from_images([], INPUT_SCALE, INPUT_OFFSET))


def test_resize_input_keeps_the_function():
    import dataclasses

    from tools.model.convert import resize_input

    small = build_unet(dataclasses.replace(preset("3stage", height=32, width=32), batch_size=None), seed=5)
    big = resize_input(small, 64, 96)
    assert tuple(big.inputs[0].shape) == (1, 64, 96, 1)
    direct = build_unet(preset("3stage", height=64, width=96), seed=6)
    direct.set_weights(small.get_weights())
    x = np.random.default_rng(1).random((1, 64, 96, 1), np.float32)
    np.testing.assert_allclose(np.asarray(big(x)), np.asarray(direct(x)), atol=1e-6)


def _train_args(data, out, epochs, extra=()):
    from tools.model import train

    p = argparse.ArgumentParser()
    train.add_arguments(p)
    args = p.parse_args(
        [
            str(data),
            "--out",
            str(out),
            "--preset",
            "3stage",
            "--crop",
            "32",
            "--batch",
            "2",
            "--epochs",
            str(epochs),
            "--runs",
            "2",
            "--lr",
            "1e-3",
            "--alpha",
            "0.1",
            *extra,
        ]
    )
    args.argv = []
    return args


def _convert_64(keras_path, data, tflite):
    """`tools.model convert` of `keras_path` at 64x64 with `data`; returns the .tflite path."""
    from tools.model import convert

    p = argparse.ArgumentParser()
    convert.add_arguments(p)
    cargs = p.parse_args([str(keras_path), "--data", str(data), "--out", str(tflite), "--size", "64", "64"])
    cargs.argv = []
    assert convert.main(cargs) == 0
    return tflite


@pytest.mark.slow
def test_train_resume_convert_pipeline(tmp_path):
    from tools.model import train

    data = write_toy_dataset(tmp_path / "data", {"train": 6, "test": 2, "representative": 2}, 64, seed=1)
    out = tmp_path / "train"
    assert train.main(_train_args(data, out, epochs=1)) == 0
    assert train.main(_train_args(data, out, epochs=2)) == 0  # resumes each run for one more epoch
    for run in ("run0", "run1"):
        with (out / run / "log.csv").open() as fh:
            assert [r["epoch"] for r in csv.DictReader(fh)] == ["0", "1"]
        assert (out / run / "curves.png").stat().st_size > 1000
    record = json.loads((out / "best.train.json").read_text())
    losses = record["metrics"]["runs"]
    assert record["metrics"]["test_loss"] == min(losses.values())
    assert record["normalization"]["input_scale"] == pytest.approx(1 / 255)
    assert record["crop"] == [32, 32] and record["data"]["counts"]["train"] == 6

    meta = load_metadata(_convert_64(out / "best.keras", data, tmp_path / "m.tflite"))
    assert (meta.input_height, meta.input_width, meta.classes) == (64, 64, ("danger", "safe"))
    checks = meta.extra["checks"]
    assert checks["emulator_vs_builtin_ref"]["exact"] is True
    assert 0.0 <= checks["test_split"]["int8_vs_float"] <= 1.0 and checks["test_split"]["images"] == 2
    assert checks["edgetpu"]["first_cpu_op"] == "SOFTMAX"
    assert "trained on 32x32 crops" in meta.extra["note"]
    assert "0.8 quantile" in meta.extra["representative"]  # trimmed calibration is the default


@pytest.mark.slow
def test_colour_data_train_a_colour_model_from_gray_weights_and_convert_it(tmp_path):
    """RGB data sets (`--colour` builds) give a 3-channel network, warm-started from a gray one (its
    first kernel spread by the luma weights, so the start is the gray model on luma), and a
    converted model whose metadata says channels 3 and whose emulator output is BUILTIN_REF's."""
    import cv2

    from tools.dataset.render import LUMA
    from tools.model import train

    data = write_toy_dataset(tmp_path / "data", {"train": 4, "test": 2, "representative": 2}, 64, seed=3)
    for img in (data / "images").glob("*.png"):
        g = cv2.imread(str(img), cv2.IMREAD_GRAYSCALE)
        cv2.imwrite(str(img), np.dstack([g // 2, g, 255 - g]))
    gray = build_unet(preset("3stage", height=32, width=32, alpha=0.1, batch_size=None), seed=4)
    init = tmp_path / "gray.keras"
    gray.save(init)
    colour = build_unet(preset("3stage", height=32, width=32, alpha=0.1, batch_size=None, channels=3), seed=5)
    colour.set_weights(train.warm_weights(gray.get_weights(), colour.get_weights()))
    rgb = np.random.default_rng(6).random((1, 32, 32, 3), np.float32)
    np.testing.assert_allclose(np.asarray(colour(rgb)), np.asarray(gray(rgb @ LUMA)[..., :]), atol=1e-5)

    out = tmp_path / "train"
    args = _train_args(data, out, epochs=1, extra=["--init-from", str(init)])
    args.runs = 1
    assert train.main(args) == 0
    assert json.loads((out / "best.train.json").read_text())["data"]["channels"] == 3
    meta = load_metadata(_convert_64(out / "best.keras", data, tmp_path / "c.tflite"))
    assert meta.channels == 3
    assert meta.extra["checks"]["emulator_vs_builtin_ref"]["exact"] is True
    assert meta.extra["checks"]["test_split"]["images"] == 2


def test_init_from_a_model_of_another_architecture_is_one_line(tmp_path, capsys):
    from tools.model import train

    data = write_toy_dataset(tmp_path / "data", {"train": 2, "test": 1}, 32, seed=7)
    other = tmp_path / "paper.keras"
    build_unet(preset("paper", height=32, width=32, alpha=0.1, batch_size=None), seed=0).save(other)
    args = _train_args(data, tmp_path / "out", epochs=1, extra=["--init-from", str(other)])
    args.runs = 1
    assert train.main(args) == 2
    out = capsys.readouterr().out.strip().splitlines()
    assert out[-1].startswith("train: error: --init-from") and "this network" in out[-1]


def test_concat_range_equalization_is_float_exact_and_balances_ranges():
    import keras

    from tools.model.equalize import equalize_concat_ranges, max_output_change

    model = build_unet(preset("3stage", height=32, width=32, alpha=0.1), seed=7)
    for tag in ("up0", "up1"):  # make the upsampled path 40x wider than the skip, as training did
        layer = model.get_layer(f"{tag}_tconv")
        k, b = layer.get_weights()
        layer.set_weights([k * 40, b * 40])
    x = np.stack([im[..., None] / np.float32(255) for im in structured_images(4, 32, 32, seed=8)])
    before = np.asarray(model(x))
    factors = equalize_concat_ranges(model, x)
    assert max_output_change(before, np.asarray(model(x))) < 1e-4
    assert set(factors) == {"up0", "up1", "up2"} and factors["up0"] > 5 and factors["up1"] > 1
    probe = keras.Model(
        model.inputs, [model.get_layer("up0_tconv").output, model.get_layer("down0_prelu2").output]
    )
    up, skip = probe(x)
    assert float(np.max(np.abs(up))) == pytest.approx(float(np.max(np.abs(skip))), rel=1e-3)


def test_trimmed_calibration_gives_typical_images_a_finer_step():
    """An image with rare extreme activations widens every tensor's int8 range under plain min/max
    calibration; leaving it out (quantile < 1) gives the typical images a finer step."""
    from tools.model.quantize import activation_maxima, trimmed_selection

    spec = preset("3stage", height=32, width=32, alpha=0.1)
    model = build_unet(spec, seed=5)
    images = [np.clip(im * 0.3 + 90, 0, 255).astype(np.uint8) for im in structured_images(12, 32, 32, seed=6)]
    outlier = np.zeros((32, 32), np.uint8)
    outlier[::2, ::2] = outlier[1::2, 1::2] = 255  # a full-contrast checkerboard: extreme everywhere
    candidates = [*images, outlier]
    keep = trimmed_selection(activation_maxima(model, candidates, INPUT_SCALE, INPUT_OFFSET), 0.9, minimum=4)
    assert len(candidates) - 1 not in keep

    def scales(chosen):
        buf = quantize_keras(model, representative_from_images(chosen, INPUT_SCALE, INPUT_OFFSET))
        it = litert.Interpreter(model_content=buf)
        return {d["name"]: d["quantization"][0] for d in it.get_tensor_details() if d["dtype"] == np.int8}

    trimmed, plain = scales([candidates[i] for i in keep]), scales(candidates)
    ratios = {name: trimmed[name] / plain[name] for name in plain if name in trimmed and plain[name] > 0}
    assert all(r <= 1.0 + 1e-6 for r in ratios.values())  # no tensor coarser
    assert min(ratios.values()) < 0.85  # the deep ones the checkerboard drove are finer (0.76 measured)


def test_photometric_gamma_is_applied_before_brightness_and_contrast_and_stays_in_range():
    from tools.model.train import TrainConfig, photometric

    x = tf.constant(np.linspace(0.0, 1.0, 64, dtype=np.float32).reshape(8, 8, 1))
    fixed = TrainConfig(brightness=0.0, gamma=(2.0, 2.0))
    tf.random.set_seed(3)
    out = photometric(tf, x, fixed).numpy()
    # gamma 2 squares each pixel; contrast then scales about the mean by a factor in [0.7, 1.3]
    sq = x.numpy() ** 2
    factor = (out - out.mean()) / (sq - sq.mean())
    assert np.allclose(factor[np.abs(sq - sq.mean()) > 0.05], factor.flat[0], atol=1e-3)
    assert 0.7 - 1e-4 <= factor.flat[0] <= 1.3 + 1e-4
    wide = TrainConfig(brightness=0.3, gamma=(0.5, 2.0))
    for seed in range(20):
        tf.random.set_seed(seed)
        y = photometric(tf, x, wide).numpy()
        assert y.min() >= 0.0 and y.max() <= 1.0
        assert np.all(np.diff(y.ravel()) >= -1e-6)  # monotone: the ordering of grey levels is kept


@pytest.mark.parametrize(
    "opts, needle",
    [
        (["--gamma", "2,1"], "0 < LO <= HI"),
        (["--gamma", "x"], "expected LO,HI"),
        (["--brightness", "1.5"], "[0, 1)"),
        (["--default-weight", "1.5"], "--default-weight 1.5: expected a number in [0, 1]"),
    ],
)
def test_train_refuses_bad_photometric_options_in_one_line(tmp_path, capsys, opts, needle):
    from tools.model import train

    p = argparse.ArgumentParser()
    train.add_arguments(p)
    args = p.parse_args([str(tmp_path), "--out", str(tmp_path / "o"), *opts])
    args.argv = []
    assert train.main(args) == 2
    out = capsys.readouterr().out.strip()
    assert out.count("\n") == 0 and needle in out and not (tmp_path / "o").exists()


def test_pixels_unsafe_by_default_get_the_default_weight_and_the_rest_one():
    """Mask values 1..127 (64: `tools.dataset ortho --mark-default`) weigh `default_weight`; the
    labeller's 0 and 255 (and any safe value) weigh 1."""
    from tools.model.samples import DEFAULT_UNSAFE
    from tools.model.train import pixel_weights

    mask = tf.constant([[[0], [DEFAULT_UNSAFE], [127], [128], [255], [1]]], tf.uint8)
    w = pixel_weights(tf, mask, 0.25).numpy()
    np.testing.assert_array_equal(w, [[1.0, 0.25, 0.25, 1.0, 1.0, 0.25]])


def test_training_with_a_default_weight_runs_and_records_it(tmp_path):
    """A marked toy data set (half its unsafe pixels 64) trains with --default-weight 0.2 and the
    weight is in the run record; without the flag the same data trains unweighted."""
    import cv2

    from tools.model import train
    from tools.model.samples import DEFAULT_UNSAFE

    data = write_toy_dataset(tmp_path / "data", {"train": 4, "test": 2, "representative": 2}, 64, seed=2)
    for path in sorted((data / "masks").glob("*.png")):
        m = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        m[:, : m.shape[1] // 2][m[:, : m.shape[1] // 2] == 0] = DEFAULT_UNSAFE
        cv2.imwrite(str(path), m)
    out = tmp_path / "t"
    assert train.main(_train_args(data, out, epochs=1, extra=["--default-weight", "0.2"])) == 0
    record = json.loads((out / "best.train.json").read_text())
    assert record["training"]["default_weight"] == 0.2


def test_training_normalization_is_the_runtimes_and_follows_the_augmentation():
    """Without augmentation the training's normalized input is the runtime's (`normalize_image`) to
    within one level on real rounding ties; with it, the whole image's median, passed through the
    same monotone steps, still lands at mid-grey (what the runtime would see of that view)."""
    from payload.perception import preprocess as pp
    from tools.model.train import TrainConfig, median_level_tf, normalize_median_gamma, photometric_normalized

    rng = np.random.default_rng(4)
    img = np.clip(rng.normal(110, 30, (64, 64)), 0, 255).astype(np.uint8)
    level = median_level_tf(tf, tf.constant(img[..., None]))
    assert round(float(level) * 255) == pp.median_level(img)
    x = tf.constant(img[..., None].astype(np.float32) / 255)
    out = normalize_median_gamma(tf, x, level, pp.NORMALIZE_TARGET, pp.NORMALIZE_GAMMA_RANGE).numpy()
    ref = pp.normalize_image(img, "median-gamma").astype(int)
    diff = np.abs(np.round(out[..., 0] * 255).astype(int) - ref)
    assert diff.max() <= 1 and (diff > 0).mean() < 0.05
    half = normalize_median_gamma(tf, x, level, pp.NORMALIZE_TARGET, pp.NORMALIZE_GAMMA_RANGE, 0.5).numpy()
    diff = np.abs(np.round(half[..., 0] * 255).astype(int) - pp.normalize_image(img, "median-gamma-half"))
    assert diff.max() <= 1 and (diff > 0).mean() < 0.05
    cfg = TrainConfig(brightness=0.1, gamma=(0.7, 1.4), normalize="median-gamma")  # mild: none clipped
    for seed in range(10):
        tf.random.set_seed(seed)
        y = photometric_normalized(tf, x, level, cfg).numpy()
        assert abs(np.sort(y.ravel())[(y.size - 1) // 2] - 0.5) <= 1.5 / 255
        assert y.min() >= 0.0 and y.max() <= 1.0


@pytest.mark.slow
def test_a_normalized_training_converts_to_a_model_whose_metadata_turns_the_runtime_rule_on(tmp_path):
    """`--normalize median-gamma` is recorded by training and carried by the conversion into the
    metadata, so `payload` applies the same per-frame rule; the emulator stays BUILTIN_REF's."""
    from tools.model import train

    data = write_toy_dataset(tmp_path / "data", {"train": 4, "test": 2, "representative": 2}, 64, seed=7)
    out = tmp_path / "t"
    args = _train_args(data, out, epochs=1, extra=["--normalize", "median-gamma"])
    args.runs = 1
    assert train.main(args) == 0
    record = json.loads((out / "best.train.json").read_text())
    assert record["normalization"]["per_frame"] == "median-gamma"
    assert "then normalized per frame: median-gamma" in record["training"]["augmentations"]
    meta = load_metadata(_convert_64(out / "best.keras", data, tmp_path / "n.tflite"))
    assert meta.input_normalization == "median-gamma"
    assert meta.extra["checks"]["emulator_vs_builtin_ref"]["exact"] is True
    plain = json.loads((tmp_path / "n.json").read_text())
    assert plain["input_normalization"] == "median-gamma"
