"""Reading a data set directory written by `python -m tools.dataset build`.

Layout: DIR/images/*.png (8-bit gray, or RGB from `--colour` builds), DIR/masks/*.png (255 safe,
0 unsafe; `DEFAULT_UNSAFE` for unsafe by a hand-label file's default, written by `tools.dataset
ortho --mark-default`) and DIR/index.csv or DIR/index.json with one row per sample naming its
image, mask and split (train, test or representative). Pure numpy + OpenCV: no TensorFlow, so
conversion checks run without it.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

SPLITS = ("train", "test", "representative")
IMAGE_KEYS = ("image", "image_path", "img")
MASK_KEYS = ("mask", "mask_path", "label")
DEFAULT_UNSAFE = 64  # mask value: unsafe (<= 127) because no hand-drawn polygon says otherwise


class DatasetError(ValueError):
    """The data set directory is missing, malformed or lacks the split asked for."""


@dataclass(frozen=True)
class Sample:
    """One image/mask pair and its split."""

    image: Path
    mask: Path
    split: str
    row: dict[str, str]


def _rows(root: Path) -> list[dict[str, str]]:
    csv_path, json_path = root / "index.csv", root / "index.json"
    if csv_path.is_file():
        with csv_path.open(newline="") as fh:
            return [dict(r) for r in csv.DictReader(fh)]
    if json_path.is_file():
        raw = json.loads(json_path.read_text())
        rows = raw.get("samples", raw) if isinstance(raw, dict) else raw
        if not isinstance(rows, list):
            raise DatasetError(f"{json_path}: expected a list of samples (or {{'samples': [...]}})")
        return [{k: str(v) for k, v in r.items()} for r in rows]
    raise DatasetError(
        f"data set {root}: no index.csv or index.json (build it with python -m tools.dataset build)"
    )


def _pick(row: dict[str, str], keys: tuple[str, ...], what: str, where: Path) -> str:
    for k in keys:
        if row.get(k):
            return row[k]
    raise DatasetError(f"{where}: a row has no {what} column (one of {', '.join(keys)}): {row}")


def _resolve(root: Path, name: str, sub: str) -> Path:
    p = Path(name)
    if p.is_absolute():
        return p
    return root / p if (root / p).exists() or p.parts[:1] == (sub,) else root / sub / p


def load_samples(root: str | Path | Sequence[str | Path]) -> list[Sample]:
    """Every sample listed in the index of data set `root` (or of several, concatenated)."""
    if not isinstance(root, (str, Path)):
        return [s for r in root for s in load_samples(r)]
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"data set {root}: not a directory")
    out = []
    for row in _rows(root):
        split = row.get("split", "").strip().lower()
        if split not in SPLITS:
            raise DatasetError(f"{root}: split {split!r} is not one of {SPLITS} in row {row}")
        image = _resolve(root, _pick(row, IMAGE_KEYS, "image", root), "images")
        mask = _resolve(root, _pick(row, MASK_KEYS, "mask", root), "masks")
        out.append(Sample(image, mask, split, row))
    return out


def split(samples: list[Sample], name: str) -> list[Sample]:
    """The samples of one split; DatasetError when there are none."""
    chosen = [s for s in samples if s.split == name]
    if not chosen:
        raise DatasetError(f"data set has no '{name}' samples")
    return chosen


def read_gray(path: Path) -> np.ndarray:
    """An 8-bit [H, W] image (color files are converted to gray)."""
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise DatasetError(f"{path}: not a readable image")
    return img


def read_image(path: Path, channels: int = 1) -> np.ndarray:
    """An 8-bit image for a model with `channels` inputs: [H, W] gray (1) or [H, W, 3] RGB (3)."""
    if channels == 1:
        return read_gray(path)
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise DatasetError(f"{path}: not a readable image")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def image_channels(samples: list[Sample]) -> int:
    """3 when the data sets' images are colour, 1 when gray (the first image of each data set
    decides); DatasetError when the directories mix the two."""
    seen: dict[Path, int] = {}
    for s in samples:
        root = s.image.parent.parent
        if root not in seen:
            img = cv2.imread(str(s.image), cv2.IMREAD_UNCHANGED)
            if img is None:
                raise DatasetError(f"{s.image}: not a readable image")
            seen[root] = 3 if img.ndim == 3 and img.shape[2] >= 3 else 1
    if len(set(seen.values())) > 1:
        grey = ", ".join(str(r) for r, c in seen.items() if c == 1)
        raise DatasetError(
            f"data sets mix gray and colour images (gray: {grey}); "
            "build them all with or all without --colour"
        )
    return next(iter(seen.values()), 1)


def read_mask(path: Path) -> np.ndarray:
    """A bool [H, W] safe mask: pixel > 127 is safe (the author's rule, peers-and-limits §1.4)."""
    return read_gray(path) > 127


def fit_to(img: np.ndarray, height: int, width: int, *, nearest: bool = False) -> np.ndarray:
    """`img` resized to height x width (area for images, nearest for masks); unchanged if it fits."""
    if img.shape[:2] == (height, width):
        return img
    interp = cv2.INTER_NEAREST if nearest else cv2.INTER_AREA
    src = img.astype(np.uint8) if img.dtype == bool else img
    out = cv2.resize(src, (width, height), interpolation=interp)
    return out.astype(bool) if img.dtype == bool else out


def summary(samples: list[Sample]) -> dict[str, int]:
    """Sample counts per split."""
    counts = {s: 0 for s in SPLITS}
    for smp in samples:
        counts[smp.split] += 1
    return counts


def spread(items: list[Sample], count: int) -> list[Sample]:
    """At most `count` items evenly spaced over `items` (so every data set directory is drawn from)."""
    if count <= 0 or count >= len(items):
        return list(items)
    step = len(items) / count
    return [items[int(i * step)] for i in range(count)]
