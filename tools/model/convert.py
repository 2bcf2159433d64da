"""Convert a trained Keras U-Net to a full-integer .tflite with its .json metadata, and check it.

`python -m tools.model convert MODEL.keras --data DIR --out models/landing_unet.tflite`

The network is fully convolutional, so a model trained on crops is rebuilt at the conversion size
(default 512x512, batch 1) with the same weights. The representative data set is the data set's
`representative` split (else `train`). Checks (tools.model.verify): emulator == BUILTIN_REF on test
images, int8-vs-float agreement on the test split, and the Edge TPU report; all go in the metadata.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tools.model import samples as ds
from tools.model.meta import (
    INPUT_OFFSET,
    INPUT_SCALE,
    PAPER_E1_KERNEL,
    PAPER_E2_HISTORY,
    PAPER_THETA_DANGER,
    PAPER_THETA_SAFE,
    command_line,
    tool_versions,
    write_model,
)

if TYPE_CHECKING:
    import keras

log = logging.getLogger(__name__)


def training_sidecar(model_path: Path) -> Path:
    """`best.train.json` for `best.keras`: what train.py recorded about the model."""
    return model_path.with_name(model_path.stem + ".train.json")


def resize_input(model: keras.Model, height: int, width: int) -> keras.Model:
    """The same functional graph and weights with input [1, height, width, C] (batch fixed to 1)."""
    import keras

    config = model.get_config()
    for layer in config["layers"]:
        if layer["class_name"] == "InputLayer":
            shape = layer["config"]["batch_shape"]
            layer["config"]["batch_shape"] = [1, height, width, shape[-1]]
    clone = keras.Model.from_config(config)
    clone.set_weights(model.get_weights())
    return clone


def _names(dirs: Path | list[Path]) -> str:
    return ", ".join(str(d) for d in dirs) if isinstance(dirs, list) else str(dirs)


def load_images(
    chosen: list[ds.Sample], height: int, width: int, channels: int = 1, normalization: str = "none"
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """uint8 images (gray [H, W] or RGB [H, W, 3], as `channels` says) and bool masks of `chosen`,
    fitted to height x width and brightness-normalized as the runtime will (`normalization`)."""
    from payload.perception.preprocess import normalize_image

    images = [
        normalize_image(ds.fit_to(ds.read_image(s.image, channels), height, width), normalization)
        for s in chosen
    ]
    masks = [ds.fit_to(ds.read_mask(s.mask), height, width, nearest=True) for s in chosen]
    return images, masks


def convert(
    keras_path: Path,
    data_dir: Path | list[Path],
    out_path: Path,
    *,
    height: int = 512,
    width: int = 512,
    representative_count: int = 64,
    exact_images: int = 2,
    agreement_images: int = 0,
    theta_safe: float = PAPER_THETA_SAFE,
    theta_danger: float = PAPER_THETA_DANGER,
    name: str | None = None,
    command: str = "",
    equalize: bool = True,
    calibration_quantile: float | None = 0.8,
) -> dict[str, Any]:
    """Convert, write .tflite + .json, verify; returns the metadata's `extra` (checks included)."""
    import keras

    from tools.model import verify
    from tools.model.quantize import quantize_keras, representative_from_images

    trained = keras.models.load_model(keras_path, compile=False)
    model = resize_input(trained, height, width)
    side = training_sidecar(keras_path)
    training: dict[str, Any] = json.loads(side.read_text()) if side.is_file() else {}
    norm = training.get("normalization", {"input_scale": INPUT_SCALE, "input_offset": INPUT_OFFSET})
    scale, offset = float(norm["input_scale"]), float(norm["input_offset"])
    per_frame = str(norm.get("per_frame", "none"))  # the training's per-frame normalization

    all_samples = ds.load_samples(data_dir)
    if calibration_quantile is None:  # plain min/max over the representative split
        rep_split = "representative" if any(s.split == "representative" for s in all_samples) else "train"
        pool = ds.split(all_samples, rep_split)
    else:  # trimmed: candidates from the representative split and then the train split
        rep_split = "representative+train"
        pool = ds.split(all_samples, "representative") + ds.split(all_samples, "train")
    rep = ds.spread(pool, representative_count)
    channels = int(model.inputs[0].shape[-1])
    rep_images, _ = load_images(rep, height, width, channels, per_frame)
    factors: dict[str, float] = {}
    if equalize:
        from tools.model.equalize import equalize_concat_ranges

        probe = np.stack(
            [im.astype(np.float32) * np.float32(scale) + np.float32(offset) for im in rep_images[:8]]
        )
        factors = equalize_concat_ranges(model, probe.reshape(*probe.shape[:3], -1))
    calibration = f"{len(rep)} images of split '{rep_split}' of {_names(data_dir)} plus a 0..255 ramp"
    if calibration_quantile is not None and len(rep_images) > 1:
        from tools.model.quantize import activation_maxima, trimmed_selection

        keep = trimmed_selection(
            activation_maxima(model, rep_images, scale, offset), calibration_quantile, minimum=16
        )
        rep_images = [rep_images[i] for i in keep]
        calibration = (
            f"{len(keep)} of {len(rep)} images of split '{rep_split}' of {_names(data_dir)} "
            f"(those whose activation maxima are all within each layer's {calibration_quantile} "
            "quantile: percentile calibration by image selection) plus a 0..255 ramp"
        )
    flatbuffer = quantize_keras(model, representative_from_images(rep_images, scale, offset))

    classes = ("danger", "safe") if model.outputs[0].shape[-1] == 2 else ("safe",)
    extra: dict[str, Any] = {
        "architecture": training.get("architecture"),
        "training": training.get("training"),
        "training_data": training.get("data"),
        "metrics": dict(training.get("metrics") or {}),
        "converted_at": [height, width],
        "concat_range_equalization": factors or None,
        "trained_at": training.get("crop"),
        "representative": calibration,
        "tools": tool_versions(),
        "command": command,
    }
    if training.get("crop") and list(training["crop"]) != [height, width]:
        extra["note"] = (
            f"trained on {training['crop'][0]}x{training['crop'][1]} crops, converted at "
            f"{height}x{width} (fully convolutional)"
        )
    from payload.model.metadata import ModelMetadata

    meta = ModelMetadata(
        name=name or out_path.stem,
        input_height=height,
        input_width=width,
        channels=channels,
        input_scale=scale,
        input_offset=offset,
        classes=classes,
        safe_class="safe",
        theta_safe=theta_safe,
        theta_danger=theta_danger,
        e1_kernel=PAPER_E1_KERNEL,
        e2_history=PAPER_E2_HISTORY,
        input_normalization=per_frame,
        extra=extra,
    )
    write_model(out_path, flatbuffer, meta)

    test = [s for s in all_samples if s.split == "test"]
    checks: dict[str, Any] = {}
    if exact_images > 0:
        ex_images, _ = load_images(ds.spread(test or rep, exact_images), height, width, channels, per_frame)
        try:
            exact = verify.emulator_vs_reference(out_path, ex_images)
            checks["emulator_vs_builtin_ref"] = {**exact.__dict__, "exact": exact.exact}
        except Exception as exc:  # the emulator is another team's code: report, do not crash the tool
            checks["emulator_vs_builtin_ref"] = {"exact": False, "error": f"{type(exc).__name__}: {exc}"}
    if test:
        chosen = ds.spread(test, agreement_images)
        images, masks = load_images(chosen, height, width, channels, per_frame)
        safe_index = classes.index("safe")
        agree = verify.agreement(
            out_path,
            lambda x: np.asarray(model(x, training=False)),
            images,
            masks,
            input_scale=scale,
            input_offset=offset,
            safe_index=safe_index,
        )
        checks["test_split"] = agree.to_dict()
    try:
        checks["edgetpu"] = verify.edgetpu_summary(out_path)
    except Exception as exc:  # same: payload.model.reader/edgetpu belong to the runtime
        checks["edgetpu"] = {"error": f"{type(exc).__name__}: {exc}"}
    extra["checks"] = checks
    split = checks.get("test_split", {})
    extra["metrics"]["int8_test_pixel_accuracy"] = split.get("int8_accuracy")
    extra["metrics"]["float_test_pixel_accuracy"] = split.get("float_accuracy")
    extra["metrics"]["int8_scored_on"] = f"{split.get('images', 0)} whole test images at {height}x{width}"
    meta = dataclasses.replace(meta, extra=extra)
    write_model(out_path, flatbuffer, meta)
    return extra


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("model", type=Path, help="trained Keras model (.keras), e.g. out/train/best.keras")
    p.add_argument(
        "--data", type=Path, nargs="+", required=True, help="data set dir(s) (images/, masks/, index.csv)"
    )
    p.add_argument("--out", type=Path, required=True, help="output .tflite; its .json goes beside it")
    p.add_argument(
        "--size",
        type=int,
        nargs=2,
        default=(512, 512),
        metavar=("H", "W"),
        help="conversion input size (default 512 512)",
    )
    p.add_argument(
        "--representative",
        type=int,
        default=160,
        help="calibration candidates, spread over the representative split, then train (default 160)",
    )
    p.add_argument(
        "--calibration-quantile",
        type=float,
        default=0.8,
        help="keep the candidates whose activation maxima are within each layer's quantile (default "
        "0.8; 1 keeps all = plain min/max calibration)",
    )
    p.add_argument(
        "--exact-images",
        type=int,
        default=2,
        help="test images for the emulator == BUILTIN_REF check (0 skips it; default 2)",
    )
    p.add_argument(
        "--agreement-images",
        type=int,
        default=0,
        help="test images for the float agreement check (default 0 = the whole test split)",
    )
    p.add_argument("--theta-safe", type=float, default=PAPER_THETA_SAFE)
    p.add_argument("--theta-danger", type=float, default=PAPER_THETA_DANGER)
    p.add_argument("--name", help="model name in the metadata (default: output file stem)")
    p.add_argument(
        "--no-equalize",
        action="store_true",
        help="skip the float-exact concat range equalization (tools.model.equalize)",
    )


def main(args: argparse.Namespace) -> int:
    if args.model.suffix != ".keras" or not args.model.is_file():
        raise SystemExit(
            f"convert: error: {args.model}: not a .keras file (train one with tools.model train)"
        )
    if args.out.suffix != ".tflite":
        raise SystemExit(f"convert: error: --out {args.out}: must end in .tflite")
    if not 0.0 < args.calibration_quantile <= 1.0:
        raise SystemExit(
            f"convert: error: --calibration-quantile {args.calibration_quantile}: must be in (0, 1]"
        )
    try:
        extra = convert(
            args.model,
            args.data,
            args.out,
            height=args.size[0],
            width=args.size[1],
            representative_count=args.representative,
            exact_images=args.exact_images,
            agreement_images=args.agreement_images,
            theta_safe=args.theta_safe,
            theta_danger=args.theta_danger,
            name=args.name,
            command=command_line("python -m tools.model convert", args.argv),
            equalize=not args.no_equalize,
            calibration_quantile=args.calibration_quantile,
        )
    except ds.DatasetError as exc:
        raise SystemExit(f"convert: error: {exc}") from None
    print(f"wrote {args.out} ({args.out.stat().st_size / 1024:.0f} KiB) and its .json")
    print(json.dumps(extra["checks"], indent=2))
    exact = extra["checks"].get("emulator_vs_builtin_ref")
    if exact is not None and not exact["exact"]:
        what = "could not run" if "error" in exact else "differs from BUILTIN_REF"
        print(f"convert: warning: the numpy emulator {what} (see above)")
        return 1
    return 0
