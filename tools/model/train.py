"""`python -m tools.model train DATA [DATA...] --out DIR`: train the U-Net on data set directories.

Paper defaults: Adam, learning rate 5e-5, up to 100 epochs, early stopping on the test loss with
patience 15, categorical cross-entropy (binary for the logistic head) and accuracy, N repeated runs
keeping the lowest test loss. Augmentations: brightness, contrast, flips and 90-degree rotations;
optionally a random gamma (`--gamma LO,HI`), so that a ground's absolute brightness (which follows
the camera's exposure and the season as much as the ground) weighs less than its texture.

The network is fully convolutional, so it trains on random `--crop` crops (the test split is
scored on whole test images cut into crop-sized tiles) and converts at 512x512 later; the crop is
recorded for the metadata. Inputs are `pixel / 255` once: the author's code divided by 255 twice
(peers-and-limits §1.3); the normalization is written to DIR/best.train.json.

Resumable: each run keeps DIR/run<i>/last.keras (weights and optimizer state) and state.json after
every epoch; rerunning the same command continues where it stopped. Logs: run<i>/log.csv,
run<i>/curves.png, and DIR/best.keras + best.train.json + curves.png for the winning run.
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from payload.model.metadata import NORMALIZATIONS
from tools.model import samples as ds
from tools.model.build import spec_from_args
from tools.model.meta import INPUT_OFFSET, INPUT_SCALE, command_line, tool_versions
from tools.model.unet import HEADS, PRESETS, UNetSpec


@dataclass(frozen=True)
class TrainConfig:
    """Hyperparameters of a training job (paper defaults)."""

    epochs: int = 100
    patience: int = 15
    learning_rate: float = 5e-5
    batch_size: int = 8
    crop: int = 256
    runs: int = 1
    seed: int = 0
    steps_per_epoch: int | None = None
    max_minutes: float | None = None
    test_images: int | None = None
    init_from: str | None = None
    brightness: float = 0.15  # random additive brightness, +- this (on pixel / 255)
    gamma: tuple[float, float] | None = None  # random gamma, log-uniform in [lo, hi]; None: off
    default_weight: float = 1.0  # loss weight of mask pixels 1..127 (unsafe by a label file's default)
    normalize: str = "none"  # per-frame input normalization, as the runtime will apply it


def photometric(tf: Any, x: Any, cfg: TrainConfig) -> Any:
    """The image-only augmentation of one training crop in [0, 1]: gamma (when on), then brightness
    and contrast, clipped to [0, 1]. The mask is untouched: none of these changes what is safe."""
    if cfg.gamma is not None:
        lo, hi = (float(v) for v in cfg.gamma)
        g = tf.exp(tf.random.uniform([], tf.math.log(lo), tf.math.log(hi)))
        x = tf.pow(tf.clip_by_value(x, 0.0, 1.0), g)
    if cfg.brightness > 0:
        x = tf.image.random_brightness(x, cfg.brightness)
    x = tf.image.random_contrast(x, 0.7, 1.3)
    return tf.clip_by_value(x, 0.0, 1.0)


def photometric_normalized(tf: Any, x: Any, level: Any, cfg: TrainConfig) -> Any:
    """`photometric` followed by the runtime's per-frame normalization `cfg.normalize` (`--normalize`).

    `level` is the median of the whole image the crop was cut from (in [0, 1]), as the runtime
    measures it on the whole model input. Every augmentation step is a monotone pixel map, and a
    median commutes with monotone maps, so passing `level` through the same steps gives the median
    of the whole augmented image exactly; the crop is then normalized with the exponent the
    runtime would choose for that view (`payload.perception.preprocess.median_gamma`) and rounded
    to 8 bits, as the runtime's table does.
    """
    if cfg.gamma is not None:
        lo, hi = (float(v) for v in cfg.gamma)
        g = tf.exp(tf.random.uniform([], tf.math.log(lo), tf.math.log(hi)))
        x, level = tf.pow(tf.clip_by_value(x, 0.0, 1.0), g), tf.pow(tf.clip_by_value(level, 0.0, 1.0), g)
    if cfg.brightness > 0:
        delta = tf.random.uniform([], -cfg.brightness, cfg.brightness)
        x, level = x + delta, level + delta
    factor = tf.random.uniform([], 0.7, 1.3)
    mean = tf.reduce_mean(x)
    x, level = (x - mean) * factor + mean, (level - mean) * factor + mean
    x, level = tf.clip_by_value(x, 0.0, 1.0), tf.clip_by_value(level, 0.0, 1.0)
    return normalize_median_gamma(tf, x, level, *_normalize_rule(cfg.normalize))


def normalize_median_gamma(
    tf: Any, x: Any, level: Any, target: float, bounds: tuple[float, float], strength: float = 1.0
) -> Any:
    """x ** G rounded to 8 bits, G = log(target) / log(level) clamped to `bounds`, then raised to
    `strength` (the runtime's rule, `preprocess.median_gamma`)."""
    lo, hi = bounds
    safe = tf.clip_by_value(level, 1e-6, 1.0 - 1e-6)
    g = tf.math.log(tf.constant(target, tf.float32)) / tf.math.log(safe)
    g = tf.where(level <= 0.0, lo, tf.where(level >= 1.0, hi, tf.clip_by_value(g, lo, hi)))
    if strength != 1.0:
        g = tf.pow(g, strength)
    return tf.round(255.0 * tf.pow(tf.clip_by_value(x, 0.0, 1.0), g)) / 255.0


def median_level_tf(tf: Any, img: Any) -> Any:
    """The lower median of a uint8 image's values over 255 (`preprocess.median_level`, in tf)."""
    counts = tf.math.bincount(tf.cast(tf.reshape(img, [-1]), tf.int32), minlength=256, maxlength=256)
    half = (tf.size(img) + 1) // 2
    level = tf.argmax(tf.cast(tf.cumsum(counts) >= half, tf.int32), output_type=tf.int32)
    return tf.cast(level, tf.float32) / 255.0


def pixel_weights(tf: Any, mask: Any, default_weight: float) -> Any:
    """Per-pixel loss weights [..., H, W] of a uint8 mask [..., H, W, 1]: `default_weight` on the
    values 1..127 (`samples.DEFAULT_UNSAFE`: unsafe only because no polygon was drawn there), 1 on
    the labeller's own 0 and 255 and on every mask that has no such value."""
    m = mask[..., 0]
    by_default = tf.logical_and(m > 0, m <= 127)
    return tf.where(by_default, tf.constant(default_weight, tf.float32), tf.constant(1.0, tf.float32))


def _decode(tf: Any, path: Any, channels: int = 1) -> Any:
    return tf.io.decode_png(tf.io.read_file(path), channels=channels)


def make_datasets(
    tf: Any, data: list[Path], cfg: TrainConfig, head: str, channels: int = 1
) -> tuple[Any, Any, dict[str, Any]]:
    """(train, test) tf.data pipelines and a data summary.

    Train: cached decoded images -> shuffle -> random crop (image and mask together) -> flips and
    rot90 -> gamma/brightness/contrast on the image only (`photometric`) -> batch. Test:
    crop-sized tiles, no augmentation.
    """
    all_samples = ds.load_samples(data)
    train, test = ds.split(all_samples, "train"), ds.split(all_samples, "test")
    crop = cfg.crop
    c = channels  # gray 1 or RGB 3 (`ds.image_channels`; PNG decoding gives RGB order)

    normalized = cfg.normalize != "none"

    def load(img_path: Any, mask_path: Any) -> tuple[Any, ...]:
        img = _decode(tf, img_path, c)
        return img, _decode(tf, mask_path), median_level_tf(tf, img)  # the whole image's median

    weighted = cfg.default_weight != 1.0

    def to_xy(img: Any, mask: Any) -> tuple[Any, ...]:
        x = tf.cast(img, tf.float32) * INPUT_SCALE + INPUT_OFFSET
        safe = tf.cast(mask > 127, tf.float32)  # the author's rule: (127, 255] is safe
        y = tf.concat([1.0 - safe, safe], axis=-1) if head == "softmax" else safe
        if not weighted:
            return x, y
        return x, y, pixel_weights(tf, mask, cfg.default_weight)

    def augment(img: Any, mask: Any, level: Any) -> tuple[Any, ...]:
        both = tf.concat([img, mask], axis=-1)
        both = tf.image.random_crop(both, [crop, crop, c + 1])
        both = tf.image.random_flip_left_right(both)
        both = tf.image.random_flip_up_down(both)
        both = tf.image.rot90(both, k=tf.random.uniform([], 0, 4, dtype=tf.int32))
        img, mask = both[..., :c], both[..., c:]
        x, *rest = to_xy(img, mask)
        if normalized:
            return (photometric_normalized(tf, x, level, cfg), *rest)
        return (photometric(tf, x, cfg), *rest)

    def tiles(img: Any, mask: Any, level: Any) -> Any:
        # The central n*crop square cut into n x n crop-sized tiles: the test split is scored on
        # (nearly) whole images at the training input size.
        both = tf.concat([img, mask], axis=-1)
        h, w = tf.shape(both)[0], tf.shape(both)[1]
        n = tf.maximum(tf.minimum(h, w) // crop, 1)
        both = tf.image.resize_with_crop_or_pad(both, n * crop, n * crop)
        both = tf.reshape(both, [n, crop, n, crop, c + 1])
        both = tf.reshape(tf.transpose(both, [0, 2, 1, 3, 4]), [n * n, crop, crop, c + 1])
        return tf.data.Dataset.from_tensor_slices((both, tf.fill([n * n], level)))

    def split_xy(both: Any, level: Any) -> tuple[Any, ...]:
        x, *rest = to_xy(both[..., :c], both[..., c:])
        if normalized:  # as the runtime: the whole image's median, no augmentation
            x = normalize_median_gamma(tf, x, level, *_normalize_rule(cfg.normalize))
        return (x, *rest)

    def paths(chosen: list[ds.Sample]) -> Any:
        return tf.data.Dataset.from_tensor_slices(
            ([str(s.image) for s in chosen], [str(s.mask) for s in chosen])
        )

    autotune = tf.data.AUTOTUNE
    train_ds = (
        paths(train)
        .map(load, num_parallel_calls=autotune)
        .cache()
        .shuffle(len(train), seed=cfg.seed, reshuffle_each_iteration=True)
        .map(augment, num_parallel_calls=autotune)
        .batch(cfg.batch_size, drop_remainder=True)
        .prefetch(2)
    )
    if cfg.steps_per_epoch:
        train_ds = train_ds.repeat()
    if cfg.test_images:
        test = ds.spread(test, cfg.test_images)
    test_ds = paths(test).map(load).flat_map(tiles).map(split_xy).batch(cfg.batch_size).cache().prefetch(2)
    first = ds.read_image(train[0].image, c)
    summary = {
        "channels": c,
        "dirs": [str(d) for d in data],
        "counts_per_dir": {str(d): ds.summary(ds.load_samples(d)) for d in data},
        "counts": ds.summary(all_samples),
        "image_size": list(first.shape),
        "safe_fraction_train": _safe_fraction(train[:200]),
    }
    return train_ds, test_ds, summary


def _normalize_rule(kind: str) -> tuple[float, tuple[float, float], float]:
    """(target, gamma bounds, strength) of a per-frame normalization, as the runtime applies it."""
    from payload.model.metadata import NORMALIZE_STRENGTH
    from payload.perception.preprocess import NORMALIZE_GAMMA_RANGE, NORMALIZE_TARGET

    return NORMALIZE_TARGET, NORMALIZE_GAMMA_RANGE, NORMALIZE_STRENGTH[kind]


def _safe_fraction(chosen: list[ds.Sample]) -> float:
    fracs = [float(ds.read_mask(s.mask).mean()) for s in chosen]
    return round(sum(fracs) / max(len(fracs), 1), 4)


def run_state(run_dir: Path) -> dict[str, Any]:
    """The resumable state of one run: epochs done, best test loss, epochs since the best."""
    path = run_dir / "state.json"
    if path.is_file():
        return json.loads(path.read_text())
    return {"epoch": 0, "best_val_loss": None, "best_epoch": None, "wait": 0}


def make_state_callback(keras: Any, run_dir: Path, state: dict[str, Any], cfg: TrainConfig, t0: float) -> Any:
    """Saves last.keras/best.keras and state.json after every epoch; early stopping and time cap."""

    class RunState(keras.callbacks.Callback):
        def on_epoch_end(self, epoch: int, logs: dict[str, float] | None = None) -> None:
            logs = logs or {}
            loss = float(logs.get("val_loss", float("inf")))
            state["epoch"] = epoch + 1
            best = state["best_val_loss"]
            if best is None or loss < best:
                state.update(
                    best_val_loss=loss,
                    best_epoch=epoch + 1,
                    wait=0,
                    best_logs={k: float(v) for k, v in logs.items()},
                )
                self.model.save(run_dir / "best.keras")
            else:
                state["wait"] += 1
            self.model.save(run_dir / "last.keras")
            if state["wait"] >= cfg.patience:
                self.model.stop_training = True
            if cfg.max_minutes is not None and (time.monotonic() - t0) / 60 >= cfg.max_minutes:
                state["stopped_for_time"] = True
                self.model.stop_training = True
            (run_dir / "state.json").write_text(json.dumps(state, indent=2))

    return RunState()


def plot_curves(log_csv: Path, png: Path, title: str) -> None:
    """Loss and accuracy per epoch (train and test) from a Keras CSVLogger file."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with log_csv.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return
    epochs = [int(r["epoch"]) + 1 for r in rows]
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, key in zip(axes, ("loss", "accuracy"), strict=True):
        for prefix, label in (("", "train"), ("val_", "test")):
            if prefix + key in rows[0]:
                ax.plot(epochs, [float(r[prefix + key]) for r in rows], label=label)
        ax.set_xlabel("epoch")
        ax.set_ylabel(key)
        ax.legend()
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    plt.close(fig)


def train_run(
    spec: UNetSpec, cfg: TrainConfig, data: list[Path], run_dir: Path, seed: int, t0: float
) -> dict[str, Any]:
    """One (resumable) run; returns its state (best test loss and that epoch's logs)."""
    import keras
    import tensorflow as tf

    from tools.model.unet import build_unet

    run_dir.mkdir(parents=True, exist_ok=True)
    state = run_state(run_dir)
    state.pop("stopped_for_time", None)
    if state["wait"] >= cfg.patience or state["epoch"] >= cfg.epochs:  # finished under this config
        return state
    keras.utils.set_random_seed(seed)
    train_ds, test_ds, _ = make_datasets(
        tf, data, TrainConfig(**{**asdict(cfg), "seed": seed}), spec.head, spec.channels
    )
    last = run_dir / "last.keras"
    if last.is_file() and state["epoch"] > 0:
        model = keras.models.load_model(last)
        print(f"resuming {run_dir.name} after epoch {state['epoch']}", flush=True)
    else:
        train_spec = UNetSpec(**{**asdict(spec), "height": cfg.crop, "width": cfg.crop, "batch_size": None})
        model = build_unet(train_spec, seed=seed)
        if cfg.init_from:  # warm start: same architecture, weights of an earlier model
            source = keras.models.load_model(cfg.init_from, compile=False).get_weights()
            model.set_weights(warm_weights(source, model.get_weights(), cfg.init_from))
            print(f"{run_dir.name}: initial weights from {cfg.init_from}", flush=True)
        loss = "categorical_crossentropy" if spec.head == "softmax" else "binary_crossentropy"
        metric = "categorical_accuracy" if spec.head == "softmax" else "binary_accuracy"
        model.compile(
            optimizer=keras.optimizers.Adam(cfg.learning_rate),
            loss=loss,
            metrics=[_named_accuracy(keras, metric)],
        )
    log_csv = run_dir / "log.csv"
    model.fit(
        train_ds,
        validation_data=test_ds,
        epochs=cfg.epochs,
        initial_epoch=state["epoch"],
        steps_per_epoch=cfg.steps_per_epoch,
        callbacks=[
            keras.callbacks.CSVLogger(str(log_csv), append=True),
            make_state_callback(keras, run_dir, state, cfg, t0),
        ],
        verbose=1 if sys.stdout.isatty() else 2,
    )
    plot_curves(log_csv, run_dir / "curves.png", f"{spec.name} {run_dir.name} (seed {seed})")
    return state


class WarmStartError(ValueError):
    """`--init-from` names a model whose weights do not fit this network."""


def warm_weights(source: list[np.ndarray], target: list[np.ndarray], name: str = "") -> list[np.ndarray]:
    """`source`'s weights for a network shaped as `target`: the same, except that a gray model's first
    convolution kernel [kh, kw, 1, f] becomes an RGB one [kh, kw, 3, f] by the luma weights, so the
    colour network starts as the gray one seeing the luma of its input."""
    from tools.dataset.render import LUMA  # the weights the gray data sets were made with

    if len(source) != len(target):
        raise WarmStartError(
            f"--init-from {name}: {len(source)} weight arrays, this network has {len(target)}"
        )
    out = []
    for i, (s, t) in enumerate(zip(source, target, strict=True)):
        if s.shape == t.shape:
            out.append(s)
        elif s.ndim == 4 and s.shape[2] == 1 and t.shape == (*s.shape[:2], 3, s.shape[3]):
            out.append(s * LUMA.reshape(1, 1, 3, 1).astype(s.dtype))
        else:
            raise WarmStartError(f"--init-from {name}: weight {i} is {s.shape}, this network's is {t.shape}")
    return out


def _named_accuracy(keras: Any, metric: str) -> Any:
    """The accuracy metric, named `accuracy` so logs read `accuracy`/`val_accuracy` for either head."""
    cls = (
        keras.metrics.CategoricalAccuracy
        if metric == "categorical_accuracy"
        else keras.metrics.BinaryAccuracy
    )
    return cls(name="accuracy")


def train(spec: UNetSpec, cfg: TrainConfig, data: list[Path], out: Path, command: str) -> dict[str, Any]:
    """All runs; the lowest-test-loss run's model becomes out/best.keras with out/best.train.json.
    The network takes as many input channels as the data sets' images have (gray 1, RGB 3)."""
    spec = UNetSpec(**{**asdict(spec), "channels": ds.image_channels(ds.load_samples(data))})
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    results = []
    for i in range(cfg.runs):
        state = train_run(spec, cfg, data, out / f"run{i}", cfg.seed + i, t0)
        results.append((i, state))
        if state.get("stopped_for_time"):
            print(f"stopping: --max-minutes {cfg.max_minutes} reached during run{i}", flush=True)
            break
    scored = [(s["best_val_loss"], i, s) for i, s in results if s.get("best_val_loss") is not None]
    if not scored:
        raise RuntimeError("no epoch finished; nothing to keep")
    _, best_i, best = min(scored)
    run_dir = out / f"run{best_i}"
    shutil.copyfile(run_dir / "best.keras", out / "best.keras")
    if (run_dir / "curves.png").is_file():
        shutil.copyfile(run_dir / "curves.png", out / "curves.png")
    import tensorflow as tf

    *_, data_summary = make_datasets(tf, data, cfg, spec.head, spec.channels)
    logs = best.get("best_logs", {})
    record = {
        "architecture": asdict(spec),
        "crop": [cfg.crop, cfg.crop],
        "normalization": {
            "input_scale": INPUT_SCALE,
            "input_offset": INPUT_OFFSET,
            "note": "pixel/255 once (the author's code divided by 255 twice)",
            "per_frame": cfg.normalize,
        },
        "training": {
            **asdict(cfg),
            "optimizer": "adam",
            "best_run": best_i,
            "best_epoch": best["best_epoch"],
            "epochs_run": best["epoch"],
            "runs_done": len(results),
            "augmentations": [
                "random crop",
                "flip lr",
                "flip ud",
                "rot90",
                *([f"gamma {cfg.gamma[0]:g}-{cfg.gamma[1]:g}"] if cfg.gamma else []),
                f"brightness {cfg.brightness:g}",
                "contrast 0.7-1.3",
                *([f"then normalized per frame: {cfg.normalize}"] if cfg.normalize != "none" else []),
            ],
            "wall_minutes": round((time.monotonic() - t0) / 60, 1),
            "stopped_for_time": bool(best.get("stopped_for_time")),
        },
        "data": data_summary,
        "metrics": {
            "train_loss": logs.get("loss"),
            "train_accuracy": logs.get("accuracy"),
            "test_loss": logs.get("val_loss"),
            "test_accuracy": logs.get("val_accuracy"),
            "test_scored_on": (
                f"{cfg.test_images or 'all'} test images, each cut into {cfg.crop}x{cfg.crop} tiles "
                "covering its central square"
            ),
            "paper": {
                "train_accuracy": 0.667,
                "test_accuracy": 0.815,
                "train_loss": 0.613,
                "test_loss": 0.373,
            },
            "runs": {f"run{i}": s.get("best_val_loss") for i, s in results},
        },
        "tools": tool_versions(),
        "command": command,
    }
    (out / "best.train.json").write_text(json.dumps(record, indent=2) + "\n")
    return record


def add_arguments(p: argparse.ArgumentParser) -> None:
    d = TrainConfig()
    p.add_argument("data", type=Path, nargs="+", help="data set dir(s) from python -m tools.dataset build")
    p.add_argument("--out", type=Path, required=True, help="output dir (checkpoints, logs, best.keras)")
    p.add_argument("--preset", choices=list(PRESETS), default="paper")
    p.add_argument("--width-multiplier", type=float, default=1.0)
    p.add_argument("--bridge", type=int, help="bridge filters (paper code: 16)")
    p.add_argument("--head", choices=HEADS, help="override the preset's head")
    p.add_argument("--alpha", type=float, default=None, help="fixed PReLU alpha (paper code: 0 = ReLU)")
    p.add_argument("--epochs", type=int, default=d.epochs)
    p.add_argument("--patience", type=int, default=d.patience, help="early stopping on test loss")
    p.add_argument("--lr", type=float, default=d.learning_rate, help="Adam learning rate")
    p.add_argument("--batch", type=int, default=d.batch_size)
    p.add_argument("--crop", type=int, default=d.crop, help="square training crop (multiple of 16)")
    p.add_argument("--runs", type=int, default=d.runs, help="repeated runs; the lowest test loss is kept")
    p.add_argument("--seed", type=int, default=d.seed, help="run i uses seed + i")
    p.add_argument("--steps-per-epoch", type=int, help="batches per epoch (default: one pass over train)")
    p.add_argument("--max-minutes", type=float, help="stop after the epoch that passes this wall time")
    p.add_argument("--init-from", help="start from this .keras model's weights (same architecture)")
    p.add_argument("--test-images", type=int, help="score N test images (evenly spread) each epoch")
    p.add_argument(
        "--brightness", type=float, default=d.brightness, help="random brightness, +- this on pixel/255"
    )
    p.add_argument(
        "--gamma",
        metavar="LO,HI",
        help="random gamma, log-uniform in [LO, HI] (e.g. 0.6,1.7; default: off)",
    )
    p.add_argument(
        "--default-weight",
        type=float,
        default=d.default_weight,
        help="loss weight of pixels unsafe only by a label file's default (masks from tools.dataset "
        "ortho --mark-default); 1 = as any unsafe pixel",
    )
    p.add_argument(
        "--normalize",
        choices=NORMALIZATIONS,
        default=d.normalize,
        help="per-frame brightness normalization, after the augmentation, as the runtime applies it "
        "(recorded for the converted model's metadata; default: none)",
    )


def main(args: argparse.Namespace) -> int:
    try:
        spec = spec_from_args(args.preset, args)
        UNetSpec(**{**asdict(spec), "height": args.crop, "width": args.crop})
        gamma = _gamma_range(args.gamma)
        if not 0 <= args.brightness < 1:
            raise ValueError(f"--brightness {args.brightness:g}: expected a number in [0, 1)")
        if not 0 <= args.default_weight <= 1:
            raise ValueError(f"--default-weight {args.default_weight:g}: expected a number in [0, 1]")
    except ValueError as exc:
        print(f"train: error: {exc}")
        return 2
    cfg = TrainConfig(
        args.epochs,
        args.patience,
        args.lr,
        args.batch,
        args.crop,
        args.runs,
        args.seed,
        args.steps_per_epoch,
        args.max_minutes,
        args.test_images,
        args.init_from,
        args.brightness,
        gamma,
        args.default_weight,
        args.normalize,
    )
    try:
        record = train(spec, cfg, args.data, args.out, command_line("python -m tools.model train", args.argv))
    except (ds.DatasetError, WarmStartError) as exc:
        print(f"train: error: {exc}")
        return 2
    m = record["metrics"]
    print(
        f"best run {record['training']['best_run']} epoch {record['training']['best_epoch']}: "
        f"test loss {m['test_loss']:.4f} accuracy {m['test_accuracy']:.4f} "
        f"(paper: 0.373 / 0.815); wrote {args.out / 'best.keras'}"
    )
    return 0


def _gamma_range(text: str | None) -> tuple[float, float] | None:
    """--gamma LO,HI as a range with 0 < LO <= HI; ValueError with the option's text otherwise."""
    if text is None:
        return None
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"--gamma {text!r}: expected LO,HI, e.g. 0.6,1.7") from None
    if not 0 < lo <= hi:
        raise ValueError(f"--gamma {text!r}: expected 0 < LO <= HI")
    return lo, hi
