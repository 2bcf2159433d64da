"""The paper's real-world protocol: labelled videos, per-video safety prediction, accuracy tables.

Manifest (paths relative to the manifest's folder):

CSV, one video per line, `video,label[,square]`; a header line and `#` comments are allowed::

    video,label,square
    field.mp4,safe
    archery_target.mp4,unsafe,0.15

TOML, an array of tables::

    [[video]]
    path = "field.mp4"
    label = "safe"        # safe | unsafe (also true/false, 1/0, yes/no)
    square = 0.3          # optional: central square (fraction if <= 1, else source pixels)

Labels: safe means the site in the centre of the video is a safe landing site.
The sweep: θs in 0.1..0.9, θd = 1 - θs, each for raw output, E1 alone, E2 alone and E1+E2 (V1 is
θs = θd = 0.5, V2 the best θs). Inference runs once per video; every setting is evaluated on the
same P(safe)/P(danger) planes frame by frame, each with its own E2 window and vote.
"""

from __future__ import annotations

import csv
import dataclasses
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from payload.errors import InputError
from payload.perception.e1 import box_blur_unsafe
from payload.perception.masks import unsafe_mask
from payload.perception.pipeline import PostSettings, SiteEvaluator, square_side_mask_px
from payload.perception.verdict import video_verdict

SWEEP = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)
V1_THETA = 0.5
COMBOS = {"raw": (False, False), "E1": (True, False), "E2": (False, True), "E1+E2": (True, True)}

_LABELS = {
    "safe": True, "1": True, "true": True, "yes": True,
    "unsafe": False, "0": False, "false": False, "no": False,
}  # fmt: skip


@dataclass(frozen=True)
class ManifestEntry:
    """One labelled validation video."""

    video: Path
    safe: bool
    square: float | None = None


def parse_label(text: object, where: str) -> bool:
    key = str(text).strip().lower()
    if key not in _LABELS:
        raise InputError(f"{where}: label {text!r} is not safe or unsafe")
    return _LABELS[key]


def parse_square(text: object, where: str) -> float | None:
    if text is None or (isinstance(text, str) and not text.strip()):
        return None
    try:
        value = float(text)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise InputError(f"{where}: square {text!r} is not a number") from None
    if not value > 0:
        raise InputError(f"{where}: square {value} must be > 0")
    return value


def load_manifest(path: str | Path) -> list[ManifestEntry]:
    """The entries of a CSV or TOML manifest (by extension; .toml is TOML, anything else CSV)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"manifest {path}: no such file")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"manifest {path}: cannot read ({exc})") from None
    entries = _parse_toml(path, text) if path.suffix.lower() == ".toml" else _parse_csv(path, text)
    if not entries:
        raise InputError(f"manifest {path}: lists no videos")
    return entries


def _parse_csv(path: Path, text: str) -> list[ManifestEntry]:
    out: list[ManifestEntry] = []
    lines = [
        (n, line)
        for n, line in enumerate(text.splitlines(), 1)
        if line.strip() and not line.lstrip().startswith("#")
    ]
    for i, (n, line) in enumerate(lines):
        row = next(csv.reader([line]))
        row = [c.strip() for c in row]
        where = f"manifest {path} line {n}"
        if (
            i == 0
            and len(row) >= 2
            and row[0].lower() in ("video", "path", "file")
            and row[1].lower() == "label"
        ):
            continue  # header
        if len(row) not in (2, 3):
            raise InputError(f"{where}: expected video,label[,square], got {len(row)} fields")
        square = parse_square(row[2], where) if len(row) == 3 else None
        out.append(ManifestEntry(path.parent / row[0], parse_label(row[1], where), square))
    return out


def _parse_toml(path: Path, text: str) -> list[ManifestEntry]:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"manifest {path}: invalid TOML ({exc})") from None
    items = data.get("video", data.get("videos"))
    if not isinstance(items, list):
        raise InputError(f"manifest {path}: expected [[video]] tables with path and label")
    out: list[ManifestEntry] = []
    for i, item in enumerate(items, 1):
        where = f"manifest {path} video {i}"
        if not isinstance(item, dict) or "path" not in item or "label" not in item:
            raise InputError(f"{where}: needs path and label")
        out.append(
            ManifestEntry(path.parent / str(item["path"]), parse_label(item["label"], where),
                          parse_square(item.get("square"), where))
        )  # fmt: skip
    return out


class SweepEvaluator:
    """Every (post-processing combination, θs) setting for one video, fed the same planes per frame.

    Per θs the threshold mask and its E1 blur are computed once and shared by the four
    combinations; each setting keeps its own E2 window and vote. Equivalent to one
    `SiteEvaluator` per setting (tested), at a quarter of the mask work.
    """

    def __init__(self, base: PostSettings, thetas: tuple[float, ...] = SWEEP) -> None:
        self.base = base
        self.thetas = thetas
        self.evaluators: dict[tuple[str, float], SiteEvaluator] = {}
        for combo, (e1, e2) in COMBOS.items():
            for t in thetas:
                s = dataclasses.replace(base, theta_safe=t, theta_danger=round(1.0 - t, 10), e1=e1, e2=e2)
                self.evaluators[(combo, t)] = SiteEvaluator(s)

    def update(self, p_safe: np.ndarray, p_danger: np.ndarray, mask_px_per_source_px: float) -> None:
        side = square_side_mask_px(self.base.square, mask_px_per_source_px)
        for t in self.thetas:
            raw = unsafe_mask(p_safe, p_danger, t, round(1.0 - t, 10))
            blurred = box_blur_unsafe(raw, self.base.e1_kernel, self.base.e1_threshold)
            for combo, (e1, e2) in COMBOS.items():
                ev = self.evaluators[(combo, t)]
                mask = blurred if e1 else raw
                if e2:
                    mask = ev.history.push(mask)
                ev.judge(mask, side)

    def predictions(self) -> dict[tuple[str, float], float]:
        return {k: ev.vote.prediction for k, ev in self.evaluators.items()}


@dataclass
class VideoResult:
    """One validated video: its label, the configured setting's prediction and every sweep prediction."""

    entry: ManifestEntry
    frames: int
    prediction: float
    sweep: dict[tuple[str, float], float]

    @property
    def verdict(self) -> bool:
        return video_verdict(self.prediction) and self.frames > 0

    @property
    def correct(self) -> bool:
        return self.verdict == self.entry.safe


def accuracy(results: list[VideoResult], thetas: tuple[float, ...] = SWEEP) -> dict[str, dict[float, float]]:
    """combo -> θs -> fraction of videos whose verdict matches the label."""
    out: dict[str, dict[float, float]] = {}
    for combo in COMBOS:
        out[combo] = {}
        for t in thetas:
            hits = [video_verdict(r.sweep[(combo, t)]) == r.entry.safe for r in results]
            out[combo][t] = float(np.mean(hits)) if hits else 0.0
    return out


def v1_v2(acc: dict[str, dict[float, float]]) -> dict[str, dict[str, float]]:
    """Per combo: V1 (θs = 0.5), V2 (the best θs; ties go to the θs nearest 0.5) and that θs."""
    out: dict[str, dict[str, float]] = {}
    for combo, by_t in acc.items():
        best_t = max(by_t, key=lambda t: (by_t[t], -abs(t - V1_THETA)))
        out[combo] = {"v1": by_t.get(V1_THETA, float("nan")), "v2": by_t[best_t], "best_theta_safe": best_t}
    return out


def format_table(summary: dict[str, dict[str, float]]) -> str:
    """The results table, one row per post-processing combination, like the paper's V1/V2 columns."""
    lines = [f"{'post-processing':<16} {'V1 (θs=0.5)':>12} {'V2 (best θs)':>13} {'best θs':>8}"]
    for combo, row in summary.items():
        lines.append(f"{combo:<16} {row['v1']:>12.3f} {row['v2']:>13.3f} {row['best_theta_safe']:>8.1f}")
    return "\n".join(lines)


# The paper's best U-Net (Springer, Gudmundsson, Kyas 2025, results table): for comparison only.
PAPER_RESULTS = {"train_accuracy": 0.667, "test_accuracy": 0.815, "train_loss": 0.613, "test_loss": 0.373,
                 "v1": 0.778, "v2": 0.833}  # fmt: skip


def format_paper_table(metrics: dict[str, Any], summary: dict[str, dict[str, float]], combo: str) -> str:
    """The paper's results-table layout: the model's training/testing accuracy and loss (from its
    metadata, where the training tools recorded them) beside V1/V2 of `combo` measured here."""
    row = summary.get(combo, {})
    ours = {**metrics, "v1": row.get("v1"), "v2": row.get("v2")}
    keys = ("train_accuracy", "test_accuracy", "train_loss", "test_loss", "v1", "v2")
    heads = ("train acc", "test acc", "train loss", "test loss", "V1", "V2")

    def line(name: str, values: dict[str, Any]) -> str:
        cells = [
            f"{values[k]:>{len(h)}.3f}" if isinstance(values.get(k), int | float) else f"{'-':>{len(h)}}"
            for k, h in zip(keys, heads, strict=True)
        ]
        return f"{name:<12} " + " ".join(cells)

    return "\n".join([
        f"{'':<12} " + " ".join(heads),
        line("this model", ours),
        line("paper", PAPER_RESULTS),
        f"(V1/V2 here with {combo}; accuracy and loss as recorded in the model's metadata)",
    ])  # fmt: skip
