"""Pipeline benchmark: everything but the model, per stage, and replay throughput vs bare invoke.

    python -m benchmarks.pipeline [--frames N] [--model M] [--backend litert|sleep:MS] [--threads T]

Part 1: a 1920x1080 synthetic flight (textured ground, a moving hazard) into a 512x512 model input;
median ms of decode, preprocess, frame gate, postprocess (probabilities + thresholds), E1, E2, verdict,
landing pixel and annotation, each alone, over N frames; and the sum preprocess..landing against
the 5 ms target. The probability maps are synthetic (smooth field + hazards), so the post-processing
sees realistic mask structure without depending on any model's quality.

Part 2: frames/s of the bare `backend.infer` loop on pre-made inputs vs `payload replay` on the same
video through the same backend (decode + preprocess + inference + post-processing overlapped);
the ratio is the target (>= 0.95). `--backend sleep:MS` replaces the model by a sleep of MS ms, which
measures the pipeline's own overhead without the model competing for the CPU.
Not a test: nothing here asserts a speed.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from payload.config import Config, FrameGateConfig, PerceptionConfig
from payload.model.backend import Backend, InferenceResult, TensorSpec
from payload.model.metadata import ModelMetadata, load_metadata
from payload.paths import default_model

W, H, M = 1920, 1080, 512


def synthetic_frames(n: int, seed: int = 0) -> list[np.ndarray]:
    """1080p BGR frames: noisy ground texture with a dark hazard drifting across the centre."""
    rng = np.random.default_rng(seed)
    base = cv2.GaussianBlur(rng.integers(0, 255, (H, W), dtype=np.uint8), (0, 0), 3)
    base = cv2.normalize(base, None, 60, 200, cv2.NORM_MINMAX)
    frames = []
    for i in range(n):
        g = np.roll(base, 4 * i, axis=1).copy()
        cv2.circle(g, (700 + 10 * i, 540), 120, 25, -1)
        frames.append(cv2.merge([g, g, g]))
    return frames


def synthetic_probabilities(n: int, seed: int = 1) -> list[np.ndarray]:
    """[512, 512, 2] (danger, safe) maps: a smooth safety field with hazards and sparse noise."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        field = cv2.GaussianBlur(rng.random((M, M)).astype(np.float32), (0, 0), 12)
        field = cv2.normalize(field, None, 0.2, 1.0, cv2.NORM_MINMAX)
        cv2.circle(field, (180 + 3 * i, 256), 60, 0.05, -1)
        field[rng.random((M, M)) < 0.02] = 0.1  # sparse unsafe pixels
        out.append(np.dstack([1.0 - field, field]).astype(np.float32))
    return out


def median_ms(samples: list[float]) -> float:
    return statistics.median(samples)


def stage_costs(
    frames: list[np.ndarray], probs: list[np.ndarray], video: Path, gate: bool = True
) -> dict[str, float]:
    """Median ms of each stage; `gate` False measures the stages as they were before the frame gate."""
    from payload.perception.annotate import annotate
    from payload.perception.pipeline import Perception

    spec = TensorSpec("image", (1, M, M, 1), np.dtype(np.uint8), 1 / 255, 0)
    gate_cfg = FrameGateConfig(enabled=gate)
    perception = Perception(ModelMetadata(), PerceptionConfig(theta_safe=0.5), spec, gate_cfg)
    t: dict[str, list[float]] = {
        k: []
        for k in ("decode", "preprocess", "gate", "postprocess", "e1", "e2", "verdict", "landing", "annotate")
    }
    cpu: list[float] = []
    cap = cv2.VideoCapture(str(video))
    while True:
        t0 = time.perf_counter()
        ok, _ = cap.read()
        if not ok:
            break
        t["decode"].append((time.perf_counter() - t0) * 1e3)
    cap.release()
    for i, (frame, p) in enumerate(zip(frames, probs, strict=True)):
        c0 = time.thread_time()
        perception.preprocess(frame)
        t["preprocess"].append(perception.last_preprocess_ms)
        d = perception.decide(InferenceResult({}, p, 0.0), i / 30, frame.shape, frame=frame)
        cpu.append((time.thread_time() - c0) * 1e3)
        for k in ("gate", "postprocess", "e1", "e2", "verdict", "landing"):
            t[k].append(d.timings_ms[k])
        t0 = time.perf_counter()
        annotate(frame, d, 3.4)
        t["annotate"].append((time.perf_counter() - t0) * 1e3)
    out = {k: median_ms(v[2:]) for k, v in t.items()}  # first frames warm caches up
    out["cpu_preprocess_to_landing"] = median_ms(cpu[2:])
    return out


def registered_e2_cost(probs: list[np.ndarray]) -> dict[str, float]:
    """Median ms of E2 registered to the ground (the live service's) on a level nadir camera drifting
    0.2 m a frame at 20 m, and of the view it needs (`targeting.ground_homography`)."""
    import dataclasses

    from pymavlink.dialects.v20 import ardupilotmega as mav

    from payload.mavlink.telemetry import Telemetry
    from payload.perception.pipeline import Perception
    from payload.service import targeting

    spec = TensorSpec("image", (1, M, M, 1), np.dtype(np.uint8), 1 / 255, 0)
    perception = Perception(
        ModelMetadata(), PerceptionConfig(theta_safe=0.5), spec, FrameGateConfig(enabled=False)
    )
    cam = dataclasses.replace(Config().camera, use_gimbal_attitude=False)
    intr = targeting.intrinsics_for(cam, W, H)
    e2, view_ms = [], []
    for i, p in enumerate(probs):
        t_ns = (i + 1) * 100_000_000
        tel = Telemetry()
        tel.update(mav.MAVLink_attitude_message(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0), t_ns)
        tel.update(mav.MAVLink_local_position_ned_message(0, 0.2 * i, 0.0, -20.0, 0.0, 0.0, 0.0), t_ns)
        pose = targeting.camera_pose(cam, tel, t_ns)
        t0 = time.perf_counter()
        view = targeting.ground_homography(intr, pose, 20.0)
        view_ms.append((time.perf_counter() - t0) * 1e3)
        d = perception.decide(InferenceResult({}, p, 0.0), t_ns / 1e9, (H, W, 3), ground_view=view)
        e2.append(d.timings_ms["e2"])
    return {"e2_registered": median_ms(e2[2:]), "ground_view": median_ms(view_ms[2:])}


class SleepBackend(Backend):
    """A 512x512 'model' whose invoke sleeps (releasing the GIL like a real invoke, using no CPU)."""

    name = "sleep"

    def __init__(self, seconds: float) -> None:
        self.seconds = seconds
        self.detail = f"sleep backend ({seconds * 1e3:.0f} ms per invoke)"
        self.input = TensorSpec("image", (1, M, M, 1), np.dtype(np.uint8), 1 / 255, 0)
        self.outputs = [TensorSpec("probs", (1, M, M, 2), np.dtype(np.uint8), 1 / 256, 0)]
        self._probs = synthetic_probabilities(1)[0]

    def infer(self, frame: np.ndarray) -> InferenceResult:
        t0 = time.perf_counter()
        time.sleep(self.seconds)
        return InferenceResult({}, self._probs, (time.perf_counter() - t0) * 1e3)


def throughput(
    video: Path, frames: list[np.ndarray], model: Path, backend_kind: str, threads: int, rounds: int
) -> dict:
    """Alternate bare-loop and replay runs `rounds` times (the machine's load drifts); medians."""
    from payload.commands.common import Progress
    from payload.commands.replay import replay
    from payload.model.backends import open_backend
    from payload.perception.pipeline import Perception
    from payload.perception.video import VideoReader

    cfg = Config()
    if backend_kind.startswith("sleep:"):  # pipeline overhead alone: an 'invoke' that only waits
        meta = ModelMetadata()
        backend = SleepBackend(float(backend_kind.split(":", 1)[1]) / 1e3)
    else:
        meta = load_metadata(model)
        cfg.model.backend, cfg.model.threads = backend_kind, threads
        backend = open_backend(model, backend_kind, threads)
    bare, rep, ratios = [], [], []
    try:
        perception = Perception(meta, cfg.perception, backend.input)
        inputs = [perception.preprocess(f) for f in frames]
        for x in inputs[:2]:
            backend.infer(x)  # warm-up
        for _ in range(rounds):
            t0 = time.perf_counter()
            for x in inputs:
                backend.infer(x)
            bare.append(len(inputs) / (time.perf_counter() - t0))
            with VideoReader(video) as reader:
                summary = replay(reader, backend, meta, cfg, progress=Progress(0, enabled=False))
            rep.append(summary["fps"])
            ratios.append(rep[-1] / bare[-1])
    finally:
        backend.close()
    return {
        "bare_fps": statistics.median(bare),
        "replay_fps": statistics.median(rep),
        "ratio": statistics.median(ratios),
        "ratios": ratios,
        "backend": summary["backend"],
        "frames": summary["frames"],
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--model", type=Path, default=default_model())
    ap.add_argument("--backend", default="litert", help="litert | numpy | edgetpu | sleep:MS (overhead only)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=3, help="alternating bare/replay rounds (medians)")
    ap.add_argument("--skip-throughput", action="store_true")
    ap.add_argument("--no-gate", action="store_true", help="frame gate off: the stages as before the gate")
    args = ap.parse_args(argv)
    frames = synthetic_frames(args.frames)
    probs = synthetic_probabilities(args.frames)
    with tempfile.TemporaryDirectory() as tmp:
        video = Path(tmp) / "flight.mp4"
        writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, (W, H))
        for f in frames:
            writer.write(f)
        writer.release()
        costs = stage_costs(frames, probs, video, gate=not args.no_gate)
        print(f"per-stage median ms, {W}x{H} source -> {M}x{M} model, {args.frames} frames")
        cpu = costs.pop("cpu_preprocess_to_landing")
        for k, v in costs.items():
            print(f"  {k:<12} {v:7.3f}")
        core = sum(costs[k] for k in ("preprocess", "gate", "postprocess", "e1", "e2", "verdict", "landing"))
        print(
            f"  preprocess..landing {core:.3f} ms wall (target < 5 ms: {'met' if core < 5 else 'NOT met'}), "
            f"{cpu:.3f} ms CPU time of the calling thread (OpenCV may use a second thread)"
        )
        print(
            f"  preprocess..landing without the frame gate {core - costs['gate']:.3f} ms wall "
            "(the figure comparable with trees before the gate)"
        )
        reg = registered_e2_cost(probs)
        print(
            f"  live service only: E2 registered to the ground {reg['e2_registered']:.3f} ms (image E2 "
            f"above {costs['e2']:.3f}), its view of the ground {reg['ground_view']:.3f} ms"
        )
        print(f"  load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs (load inflates wall times)")
        if args.skip_throughput:
            return 0
        if not args.model.is_file() and not args.backend.startswith("sleep:"):
            print(f"throughput: model {args.model} not found; skipped")
            return 0
        r = throughput(video, frames, args.model, args.backend, args.threads, args.rounds)
        print(
            f"throughput on {r['backend']}, {r['frames']} frames of {W}x{H}, median of {args.rounds} rounds:"
        )
        print(
            f"  bare invoke loop {r['bare_fps']:.2f} frames/s, replay {r['replay_fps']:.2f} frames/s, "
            f"ratio {r['ratio']:.3f} (target >= 0.95: {'met' if r['ratio'] >= 0.95 else 'NOT met'})"
        )
        print("  per-round ratios " + ", ".join(f"{x:.3f}" for x in r["ratios"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
