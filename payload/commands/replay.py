"""`payload replay [VIDEO]`: the landing-site pipeline on a recorded video, as the service runs it.

Deterministic by default (every frame, in order); `--realtime` paces frames at the video's fps
and drops the ones inference is too slow for (newest frame wins), counting them. Decode,
inference and post-processing run overlapped (`payload.perception.runner`).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import cv2

from payload import paths
from payload.commands.common import (
    Progress,
    add_model_options,
    add_perception_options,
    check_writable,
    config_from_args,
    open_model,
    write_json,
)
from payload.config import Config
from payload.errors import InputError
from payload.model.backend import Backend, InferenceResult
from payload.model.metadata import ModelMetadata
from payload.perception.pipeline import FrameDecision, Perception
from payload.perception.report import frame_record, percentiles
from payload.perception.runner import FrameItem, RunStats, run_video
from payload.perception.video import VideoReader


def default_video() -> Path:
    """The bundled sample video; InputError if it is missing."""
    path = paths.sample_video()
    if not path.is_file():
        raise InputError(f"the bundled sample video {path} is missing; pass a VIDEO file")
    return path


class ReplayInterrupted(KeyboardInterrupt):
    """Ctrl-C during a replay, after --report and --out were saved for the frames processed so far."""

    def __init__(self, summary: dict[str, Any]) -> None:
        super().__init__()
        self.summary = summary


def open_writer(path: Path, fps: float, width: int, height: int) -> cv2.VideoWriter:
    """An annotated-video writer (mp4v for .mp4, MJPG for .avi/.mkv)."""
    fourcc = cv2.VideoWriter_fourcc(*("mp4v" if path.suffix.lower() in (".mp4", ".m4v", ".mov") else "MJPG"))
    if path.is_dir():
        raise InputError(f"--out {path}: is a folder; give a video file name (.mp4 or .avi)")
    if path.parent and not path.parent.exists():
        raise InputError(f"--out {path}: folder {path.parent} does not exist")
    writer = cv2.VideoWriter(str(path), fourcc, fps or 10.0, (width, height))
    if not writer.isOpened():
        raise InputError(f"--out {path}: cannot write a video there (try a .mp4 or .avi name)")
    return writer


def settings_summary(perception: Perception) -> dict[str, Any]:
    """The post-processing settings in force, as the report's `settings` object."""
    s = perception.settings
    return {
        "theta_safe": s.theta_safe,
        "theta_danger": s.theta_danger,
        "e1": s.e1,
        "e1_kernel": s.e1_kernel,
        "e1_threshold": s.e1_threshold,
        "e2": s.e2,
        "e2_history": s.e2_history,
        "square": s.square,
        "min_clearance_px": perception.cfg.min_clearance_px,
    }


DESCRIPTION = (
    "Run the landing-site pipeline on a video (default: the bundled sample and model) and report the "
    "central site's safety prediction, the landing pixel and per-stage timings."
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The `payload replay` options."""
    p.add_argument("video", nargs="?", help="video file (default: the bundled sample)")
    add_model_options(p)
    add_perception_options(p)
    p.add_argument(
        "--realtime",
        action="store_true",
        help="pace frames at the video's fps and drop what inference cannot keep up with",
    )
    p.add_argument("--out", metavar="VIDEO", help="write the annotated video (.mp4 or .avi)")
    p.add_argument("--report", metavar="JSON", help="write the per-frame report and summary as JSON")
    p.add_argument("--max-frames", type=int, metavar="N", help="stop after the first N frames of the video")


def main(args: argparse.Namespace) -> int:
    """Run `payload replay`: open the model, replay the video, print (and save) the summary."""
    cfg = config_from_args(args)
    video = Path(args.video) if args.video else default_video()
    if args.max_frames is not None and args.max_frames < 1:
        raise InputError("--max-frames must be >= 1")
    for flag, out in (("--report", args.report), ("--out", args.out)):
        if out:
            check_writable(Path(out), flag)  # before the long run, not after it
    with VideoReader(video) as reader:
        backend, meta, mpath = open_model(cfg)
        try:
            summary = replay(
                reader,
                backend,
                meta,
                cfg,
                realtime=args.realtime,
                out=args.out,
                report=args.report,
                max_frames=args.max_frames,
                model=mpath,
            )
        except ReplayInterrupted as exc:
            print_summary(exc.summary)
            outputs = (("--report", args.report), ("--out", args.out))
            saved = [f"{flag} {path}" for flag, path in outputs if path]
            print(
                f"payload replay: interrupted after {exc.summary['frames']} frames"
                + (
                    f"; {' and '.join(saved)} {'hold' if len(saved) > 1 else 'holds'} those frames"
                    if saved
                    else ""
                ),
                file=sys.stderr,
            )
            return 130
        finally:
            backend.close()
    if summary["truncated"]:
        print(
            f"payload replay: warning: video {video} ended after {summary['frames_read']} of the "
            f"{summary['source']['frame_count']} frames its header declares (truncated or corrupt?); "
            "the results cover the frames read",
            file=sys.stderr,
        )
    print_summary(summary)
    return 0


def replay(
    reader: VideoReader,
    backend: Backend,
    meta: ModelMetadata,
    cfg: Config,
    *,
    realtime: bool = False,
    out: str | None = None,
    report: str | None = None,
    max_frames: int | None = None,
    model: Path | None = None,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Run the pipeline over `reader`; write --out/--report; return the summary dict."""
    perception = Perception(meta, cfg.perception, backend.input, cfg.frame_gate)
    info = reader.info
    writer = open_writer(Path(out), info.fps, info.width, info.height) if out else None
    total = (
        min(info.frame_count, max_frames)
        if max_frames and info.frame_count
        else (max_frames or info.frame_count)
    )
    progress = progress or Progress(total)
    rows: list[dict[str, Any]] = []
    last: list[FrameDecision] = []
    t_start = time.perf_counter()

    def on_result(item: FrameItem, result: InferenceResult) -> None:
        d = perception.decide(
            result,
            item.timestamp,
            item.frame.shape,
            preprocess_ms=item.timings_ms["preprocess"],
            frame=item.frame,
        )
        timings = dict(item.timings_ms)
        timings.update(d.timings_ms)
        if writer is not None:
            from payload.perception.annotate import annotate

            t0 = time.perf_counter()
            elapsed = t0 - t_start
            writer.write(annotate(item.frame, d, (len(rows) + 1) / elapsed if elapsed > 0 else None))
            timings["annotate"] = (time.perf_counter() - t0) * 1e3
        rows.append(frame_record(item.index, d, timings))
        last[:] = [d]
        progress.update(len(rows))

    interrupted = False
    try:
        stats = run_video(
            reader, backend, perception.preprocess, on_result, realtime=realtime, max_frames=max_frames
        )
    except KeyboardInterrupt:  # keep what was processed: the report and video of the frames so far
        if not rows:
            raise
        interrupted = True
        stats = RunStats(len(rows), len(rows), 0, time.perf_counter() - t_start)
    finally:
        progress.close()
        if writer is not None:
            writer.release()
    if not rows:
        raise InputError(f"video {info.path}: no frame was processed")
    final = last[0]
    summary = {
        "video": str(info.path),
        "model": str(model) if model else "",
        "backend": backend.detail or backend.name,
        "mode": "realtime" if realtime else "deterministic",
        "source": {
            "width": info.width,
            "height": info.height,
            "fps": info.fps,
            "frame_count": info.frame_count,
        },
        "frames": stats.frames_processed,
        "frames_read": stats.frames_read,
        "frames_dropped": stats.frames_dropped,
        "wall_s": round(stats.wall_s, 3),
        "fps": round(stats.fps, 3),
        "latency_ms": percentiles(rows),
        "landing_frames": sum(r["landing_px"] is not None for r in rows),  # frames with a landing pixel
        "gate_rejected": dict(perception.gate.rejected),  # reason -> frames the frame gate rejected
        "last_landing_px": rows[-1]["landing_px"],
        "last_clearance_px": rows[-1]["clearance_px"],
        "safety_prediction": round(final.safety_prediction, 6),
        "verdict": "safe" if perception.evaluator.vote.verdict else "unsafe",
        "settings": settings_summary(perception),
        "out": out or None,
        "interrupted": interrupted,
        # fewer frames than the container declares: a truncated or corrupt file
        "truncated": not interrupted
        and 0 < stats.frames_read < info.frame_count
        and (max_frames is None or stats.frames_read < max_frames),
    }
    if report:
        write_json(Path(report), {"summary": summary, "frames": rows})
    if interrupted:
        raise ReplayInterrupted(summary)
    return summary


def print_summary(s: dict[str, Any]) -> None:
    """The human-readable summary of a replay on stdout."""
    src = s["source"]
    lat = s["latency_ms"]
    post = sum(lat[k]["p50"] for k in ("postprocess", "e1", "e2", "verdict", "landing") if k in lat)
    st = s["settings"]
    print(f"video    {s['video']} ({src['width']}x{src['height']}, {src['fps']:.1f} fps)")
    print(f"model    {s['model']} on {s['backend']}")
    dropped = f", {s['frames_dropped']} dropped" if s["mode"] == "realtime" else ""
    print(
        f"frames   {s['frames']} processed{dropped} in {s['wall_s']:.1f} s: {s['fps']:.2f} frames/s "
        f"({s['mode']})"
    )
    print(
        f"latency  p50 infer {lat.get('infer', {}).get('p50', 0):.1f} ms, preprocess "
        f"{lat.get('preprocess', {}).get('p50', 0):.1f} ms, post-processing {post:.1f} ms"
    )
    e1 = f"E1 k={st['e1_kernel']}" if st["e1"] else "E1 off"
    e2 = f"E2 {st['e2_history']} frames" if st["e2"] else "E2 off"
    print(
        f"settings θs {st['theta_safe']:.2f} θd {st['theta_danger']:.2f}, {e1}, {e2}, square {st['square']:g}"
    )
    if s["last_landing_px"] is not None:
        u, v = s["last_landing_px"]
        last = f"last at ({u:.0f}, {v:.0f}) with {s['last_clearance_px']:.0f} px clearance"
    else:
        last = "none in the last frame"
    print(f"landing  a landing pixel in {s['landing_frames']} of {s['frames']} frames; {last}")
    if s["gate_rejected"]:
        why = ", ".join(f"{k} {v}" for k, v in sorted(s["gate_rejected"].items()))
        n = sum(s["gate_rejected"].values())
        print(f"gate     {n} of {s['frames']} frames rejected as untrustworthy: {why}")
    print(f"verdict  safety prediction {s['safety_prediction']:.2f} -> {s['verdict'].upper()}")
