"""Report records: one JSON-ready dict per frame, and latency percentiles per stage."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from payload.perception.pipeline import FrameDecision

STAGES = (
    "decode",
    "preprocess",
    "infer",
    "gate",
    "postprocess",
    "e1",
    "e2",
    "verdict",
    "landing",
    "annotate",
)


def frame_record(video_index: int, decision: FrameDecision, timings_ms: dict[str, float]) -> dict[str, Any]:
    """The per-frame entry of a replay report (lengths in source pixels, times in ms)."""
    landing = (
        None
        if decision.landing_px is None
        else [round(decision.landing_px[0], 2), round(decision.landing_px[1], 2)]
    )
    return {
        "index": video_index,
        "timestamp": round(decision.timestamp, 6),
        "safe_fraction": round(decision.safe_fraction, 6),
        "square_safe": decision.square_safe,
        "verdict": "safe" if decision.square_safe else "unsafe",  # this frame's verdict on the square
        "safety_prediction": round(decision.safety_prediction, 6),
        "landing_px": landing,
        "clearance_px": None if decision.clearance_px is None else round(decision.clearance_px, 2),
        "gate": decision.gate_reason,  # why the frame gate rejected the frame, "" when it passed
        "timings_ms": {k: round(v, 3) for k, v in timings_ms.items()},
    }


def percentiles(frames: Iterable[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """p50/p95/p99/mean (ms) of every stage present in the frames' `timings_ms`."""
    samples: dict[str, list[float]] = {}
    for f in frames:
        for k, v in f["timings_ms"].items():
            samples.setdefault(k, []).append(v)
    order = [s for s in STAGES if s in samples] + sorted(set(samples) - set(STAGES))
    out: dict[str, dict[str, float]] = {}
    for k in order:
        a = np.asarray(samples[k], dtype=np.float64)
        p50, p95, p99 = np.percentile(a, [50, 95, 99])
        out[k] = {
            "p50": round(float(p50), 3),
            "p95": round(float(p95), 3),
            "p99": round(float(p99), 3),
            "mean": round(float(a.mean()), 3),
        }
    return out
