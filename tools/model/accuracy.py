"""`python -m tools.model accuracy MODEL.tflite DATA [DATA...]`: pixel accuracy of a converted model
on each data set's test split, whole images, through a payload backend (int8, as it ships).

A pixel is called safe where the model's P(safe) >= θs and P(danger) < θd (the runtime's rule,
thresholds from the metadata unless given), and compared with the mask (255 safe). One line per
data directory and the total, so the synthetic and the real-appearance splits are reported apart.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from payload.errors import PayloadError
from payload.model.backends import open_backend
from payload.model.metadata import load_metadata
from payload.perception.preprocess import normalize_image
from tools.model import samples as ds


def split_accuracy(
    model: Path, data: Path, backend: str = "litert", theta_safe: float | None = None, limit: int = 0
) -> dict[str, float]:
    """{"images", "accuracy", "safe_recall", "unsafe_recall"} over `data`'s test split."""
    meta = load_metadata(model)
    ts = meta.theta_safe if theta_safe is None else theta_safe
    td = 1.0 - ts if theta_safe is not None else meta.theta_danger
    safe_i, danger_i = meta.classes.index(meta.safe_class), 1 - meta.classes.index(meta.safe_class)
    samples = ds.split(ds.load_samples([data]), "test")
    if limit:
        samples = ds.spread(samples, limit)
    runner = open_backend(model, backend)
    hits = total = safe_hit = safe_all = unsafe_hit = unsafe_all = 0
    for s in samples:
        img, truth = ds.read_image(s.image, meta.channels), ds.read_mask(s.mask) > 0.5
        img = normalize_image(img, meta.input_normalization)  # as the runtime's preprocessing
        out = runner.infer(img.reshape(*img.shape[:2], -1)).probabilities
        pred = (out[..., safe_i] >= ts) & (out[..., danger_i] < td)
        hits += int((pred == truth).sum())
        total += truth.size
        safe_hit += int((pred & truth).sum())
        safe_all += int(truth.sum())
        unsafe_hit += int((~pred & ~truth).sum())
        unsafe_all += int((~truth).sum())
    return {
        "images": len(samples),
        "accuracy": round(hits / max(total, 1), 4),
        "safe_recall": round(safe_hit / max(safe_all, 1), 4),
        "unsafe_recall": round(unsafe_hit / max(unsafe_all, 1), 4),
    }


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The verb's options."""
    p.add_argument("model", type=Path)
    p.add_argument("data", type=Path, nargs="+")
    p.add_argument("--backend", default="litert", choices=("litert", "numpy"))
    p.add_argument("--theta-safe", type=float, default=None, help="default: the model's metadata")
    p.add_argument("--limit", type=int, default=0, help="at most N test images per directory (0: all)")
    p.add_argument("--json", type=Path, help="write the results as JSON")


def main(args: argparse.Namespace) -> int:
    """Print (and optionally write) the accuracy per data set; 2 with one line on bad input."""
    results = {}
    try:
        for d in args.data:
            results[str(d)] = r = split_accuracy(args.model, d, args.backend, args.theta_safe, args.limit)
            print(
                f"{d}: {r['images']} test images, accuracy {r['accuracy']:.4f} "
                f"(safe recall {r['safe_recall']:.3f}, unsafe recall {r['unsafe_recall']:.3f})"
            )
    except (ds.DatasetError, OSError, ValueError, PayloadError) as exc:
        print(f"accuracy: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")
    return 0
