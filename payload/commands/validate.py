"""`payload validate MANIFEST`: the paper's real-world protocol on labelled videos.

Per video: the safety prediction and verdict with the configured settings, and the accuracy over
all videos for V1 (θs = θd = 0.5) and the θs sweep (V2 = best), each for raw output, E1, E2 and
E1+E2. Inference runs once per video. A video that fails is reported and skipped.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from payload.commands.common import (
    Progress,
    add_model_options,
    add_perception_options,
    check_writable,
    config_from_args,
    open_model,
    write_json,
)
from payload.errors import InputError, PayloadError
from payload.model.backend import InferenceResult
from payload.perception.pipeline import Perception
from payload.perception.preprocess import gamma_table
from payload.perception.runner import FrameItem, run_video
from payload.perception.validation import (
    COMBOS,
    SWEEP,
    ManifestEntry,
    SweepEvaluator,
    VideoResult,
    accuracy,
    format_paper_table,
    format_table,
    load_manifest,
    v1_v2,
)
from payload.perception.video import VideoReader

DESCRIPTION = (
    "Run the model once over every video of a manifest (CSV video,label[,square] or TOML [[video]] "
    "tables; paths relative to the manifest) and report per-video safety predictions and the accuracy"
    " for V1 (θs = θd = 0.5) and the θs sweep 0.1..0.9 (V2 = best), with and without E1/E2."
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The `payload validate` options."""
    p.add_argument("manifest", help="CSV or TOML manifest of labelled videos")
    add_model_options(p)
    add_perception_options(p)  # the configured setting; --square: default for videos without one
    p.add_argument("--csv", metavar="FILE", help="write every video x setting prediction as CSV")
    p.add_argument("--json", metavar="FILE", help="write the full results as JSON")
    p.add_argument("--plot", metavar="PNG", help="plot accuracy against θs (needs matplotlib)")
    p.add_argument("--max-frames", type=int, metavar="N", help="use only the first N frames of each video")
    p.add_argument(
        "--exposure",
        type=float,
        metavar="GAMMA",
        help="raise every frame's levels to this gamma before the pipeline (< 1 brighter, > 1 darker): "
        "the same sites as a camera exposed differently sees them (default: frames as recorded)",
    )


def _check_plot_available() -> None:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise InputError("--plot needs matplotlib: pip install 'payload[plot]' (or matplotlib)") from None


class _Exposed:
    """A video reader whose frames pass through a gamma lookup table (gate, model and sweep alike)."""

    def __init__(self, reader: VideoReader, gamma: float) -> None:
        self.reader, self.info = reader, reader.info
        self.lut = gamma_table(gamma)

    def frames(self) -> Any:
        for index, ts, frame in self.reader.frames():
            yield index, ts, self.lut[frame]


def validate_video(
    entry: ManifestEntry,
    backend: Any,
    meta: Any,
    cfg: Any,
    max_frames: int | None,
    progress: Progress,
    exposure: float | None = None,
) -> VideoResult:
    """Inference once over the video; the configured setting and the whole sweep from the same planes."""
    perc_cfg = cfg.perception
    if entry.square is not None:
        perc_cfg = dataclasses.replace(perc_cfg, square=entry.square)
    perception = Perception(meta, perc_cfg, backend.input, cfg.frame_gate)
    sweep = SweepEvaluator(perception.settings)
    frames = [0]
    prediction = [0.0]

    def on_result(item: FrameItem, result: InferenceResult) -> None:
        d = perception.decide(result, item.timestamp, item.frame.shape, frame=item.frame)  # configured
        p_safe, p_danger = d.p_safe, d.p_danger
        if d.gate_reason:  # a frame the gate rejects is unsafe under every setting of the sweep too
            p_safe, p_danger = np.zeros_like(p_safe), np.ones_like(p_danger)
        sweep.update(p_safe, p_danger, d.square_scale)  # every other setting, on the same planes
        prediction[0] = d.safety_prediction
        frames[0] += 1
        progress.update(frames[0])

    with VideoReader(entry.video) as reader:
        progress.total = min(reader.info.frame_count, max_frames or reader.info.frame_count)
        source = reader if exposure is None else _Exposed(reader, exposure)
        run_video(source, backend, perception.preprocess, on_result, max_frames=max_frames)
    declared = reader.info.frame_count
    if 0 < frames[0] < declared and (max_frames is None or frames[0] < max_frames):
        progress.close()
        print(
            f"warning: video {entry.video} ended after {frames[0]} of the {declared} frames its header "
            "declares (truncated or corrupt?); its prediction covers the frames read",
            file=sys.stderr,
        )
    return VideoResult(entry, frames[0], prediction[0], sweep.predictions())


def main(args: argparse.Namespace) -> int:
    """Run `payload validate`: every video of the manifest, then the accuracy tables."""
    cfg = config_from_args(args)
    entries = load_manifest(args.manifest)
    if args.plot:
        _check_plot_available()
    if args.max_frames is not None and args.max_frames < 1:
        raise InputError("--max-frames must be >= 1")
    if args.exposure is not None and not (math.isfinite(args.exposure) and 0.1 <= args.exposure <= 10):
        raise InputError(f"--exposure {args.exposure:g}: expected a gamma in [0.1, 10] (1 = as recorded)")
    for flag, out in (("--csv", args.csv), ("--json", args.json), ("--plot", args.plot)):
        if out:
            check_writable(Path(out), flag)  # before the long run, not after it
    backend, meta, mpath = open_model(cfg)
    results: list[VideoResult] = []
    failures: list[dict[str, str]] = []
    interrupted = False
    try:
        for i, entry in enumerate(entries, 1):
            label = f"[{i}/{len(entries)}] {entry.video.name} "
            progress = Progress(0, label)
            try:
                r = validate_video(entry, backend, meta, cfg, args.max_frames, progress, args.exposure)
            except KeyboardInterrupt:  # report and save the videos already finished
                progress.close()
                if not results:
                    raise
                interrupted = True
                break
            except PayloadError as exc:
                progress.close()
                failures.append({"video": str(entry.video), "error": str(exc)})
                print(f"{label}FAILED: {exc} (skipped)", file=sys.stderr)
                continue
            progress.close()
            results.append(r)
            mark = "ok" if r.correct else "WRONG"
            print(
                f"{label}{r.frames} frames, label {'safe' if entry.safe else 'unsafe'}, "
                f"prediction {r.prediction:.2f} {'SAFE' if r.verdict else 'UNSAFE'} {mark}",
                file=sys.stderr,
            )
    finally:
        backend.close()
    if not results:
        raise InputError(f"manifest {args.manifest}: no video could be validated ({len(failures)} failed)")
    acc = accuracy(results)
    table = v1_v2(acc)
    print_report(results, failures, table, cfg, meta)
    if args.csv:
        write_csv(Path(args.csv), results)
    if args.json:
        extra = {"exposure_gamma": args.exposure, "interrupted": interrupted}
        write_json(Path(args.json), {**to_json(results, failures, acc, table, str(mpath)), **extra})
    if args.plot:
        plot(Path(args.plot), acc)
    if interrupted:
        saved = [f"{flag} {out}" for flag, out in (("--csv", args.csv), ("--json", args.json),
                                                   ("--plot", args.plot)) if out]  # fmt: skip
        print(
            f"payload validate: interrupted after {len(results)} of {len(entries)} videos; the results "
            f"above{' and ' + ', '.join(saved) if saved else ''} cover those videos only",
            file=sys.stderr,
        )
        return 130
    return 0


def print_report(results: list[VideoResult], failures: list[dict[str, str]], table: dict, cfg: Any,
                 meta: Any) -> None:  # fmt: skip
    """Per-video rows and the accuracy tables on stdout."""
    n_safe = sum(r.entry.safe for r in results)
    width = max(len(r.entry.video.name) for r in results)
    print(f"{'video':<{width}}  label   frames  prediction  verdict  correct")
    for r in results:
        print(
            f"{r.entry.video.name:<{width}}  {'safe' if r.entry.safe else 'unsafe':<6} {r.frames:>7}  "
            f"{r.prediction:>10.2f}  {'safe' if r.verdict else 'unsafe':<7}  {'yes' if r.correct else 'no'}"
        )
    correct = sum(r.correct for r in results)
    print(
        f"\n{len(results)} videos ({n_safe} safe, {len(results) - n_safe} unsafe), {len(failures)} failed; "
        f"configured settings: accuracy {correct / len(results):.3f} ({correct}/{len(results)})\n"
    )
    print(format_table(table))
    combo = {(False, False): "raw", (True, False): "E1", (False, True): "E2", (True, True): "E1+E2"}[
        (bool(cfg.perception.e1), bool(cfg.perception.e2))
    ]
    print()
    print(format_paper_table(meta.extra.get("metrics", {}) or {}, table, combo))


def write_csv(path: Path, results: list[VideoResult]) -> None:
    """One CSV row per video and post-processing setting."""
    try:
        with path.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["video", "label", "frames", "post_processing", "theta_safe", "theta_danger",
                        "safety_prediction", "verdict", "correct"])  # fmt: skip
            for r in results:
                for (combo, t), pred in r.sweep.items():
                    verdict = pred >= 0.5
                    w.writerow([
                        str(r.entry.video), "safe" if r.entry.safe else "unsafe", r.frames, combo, t,
                        round(1 - t, 10), round(pred, 6), "safe" if verdict else "unsafe",
                        int(verdict == r.entry.safe),
                    ])  # fmt: skip
    except OSError as exc:
        raise InputError(f"cannot write {path}: {exc.strerror or exc}") from None


def to_json(results: list[VideoResult], failures: list[dict[str, str]], acc: dict, table: dict,
            model: str) -> dict[str, Any]:  # fmt: skip
    """The whole validation (videos, failures, accuracy, tables) as one JSON-ready dict."""

    def finite(x: float) -> float | None:
        return None if math.isnan(x) else x

    return {
        "model": model,
        "videos": [
            {
                "video": str(r.entry.video),
                "label": "safe" if r.entry.safe else "unsafe",
                "square": r.entry.square,
                "frames": r.frames,
                "safety_prediction": round(r.prediction, 6),
                "verdict": "safe" if r.verdict else "unsafe",
                "correct": r.correct,
                "sweep": {combo: {str(t): round(r.sweep[(combo, t)], 6) for t in SWEEP} for combo in COMBOS},
            }
            for r in results
        ],
        "failed": failures,
        "accuracy": {combo: {str(t): a for t, a in by_t.items()} for combo, by_t in acc.items()},
        "table": {combo: {k: finite(v) for k, v in row.items()} for combo, row in table.items()},
    }


def plot(path: Path, acc: dict[str, dict[float, float]]) -> None:
    """Accuracy against θs per post-processing setting, as an image (needs matplotlib)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for combo, by_t in acc.items():
        ax.plot(list(by_t), list(by_t.values()), marker="o", label=combo)
    ax.set_xlabel("safety threshold θs (θd = 1 - θs)")
    ax.set_ylabel("accuracy over videos")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=100)
    except OSError as exc:
        raise InputError(f"cannot write {path}: {exc.strerror or exc}") from None
    finally:
        plt.close(fig)
