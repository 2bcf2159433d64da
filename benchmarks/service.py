"""Service overheads: the isolated inference worker against an in-process backend, and target solving.

    python -m benchmarks.service [--model M] [--backend litert|numpy] [--repeats N]
    payload bench service ...

Prints medians and the ratio worker/in-process (the cost of the process isolation: pickling the
input and the probabilities through a pipe).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="payload bench service", description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=str(ROOT / "models" / "landing_unet.tflite"))
    ap.add_argument("--backend", default="litert")
    ap.add_argument("--repeats", type=int, default=10)
    args = ap.parse_args(argv)

    from payload.config import CameraConfig, MavlinkConfig
    from payload.mavlink import messages as mm
    from payload.mavlink.telemetry import Scalar, Telemetry
    from payload.model.backends import open_backend
    from payload.service.inference import BackendSpec, InferenceSupervisor
    from payload.service.targeting import intrinsics_for, solve_target

    backend = open_backend(args.model, args.backend)
    x = np.random.default_rng(0).integers(0, 255, backend.input.shape).astype(backend.input.dtype)
    sup = InferenceSupervisor([BackendSpec(args.model, args.backend)], watchdog_s=60)
    t0 = time.perf_counter()
    if not sup.ensure():
        print("the inference worker did not start")
        return 1
    start_ms = (time.perf_counter() - t0) * 1e3
    backend.infer(x)
    sup.infer(x)
    direct_t, isolated_t = [], []
    for _ in range(args.repeats):  # interleaved, so load changes on a shared machine hit both alike
        direct_t.append(_median_ms(lambda: backend.infer(x), 1))
        isolated_t.append(_median_ms(lambda: sup.infer(x), 1))
    direct, isolated = statistics.median(direct_t), statistics.median(isolated_t)
    sup.close()
    backend.close()

    cam, link = CameraConfig(hfov_deg=62.2), MavlinkConfig()
    intr = intrinsics_for(cam, 1280, 720)
    tel = Telemetry()
    now = time.monotonic_ns()
    tel.rangefinder = Scalar(10.0, now)

    def solve_and_encode():
        t, _ = solve_target((900.0, 200.0), intr, cam, link, tel, now, now)
        mm.landing_target_angles(now // 1000, t.frame, t.angle_x, t.angle_y, t.distance)

    solve_us = _median_ms(solve_and_encode, 2000) * 1e3

    print(
        f"model {Path(args.model).name} input {list(backend.input.shape)} on {args.backend}, "
        f"{args.repeats} repeats"
    )
    print(f"in-process invoke          median {direct:8.2f} ms")
    print(
        f"isolated worker round trip median {isolated:8.2f} ms  (x{isolated / direct:.3f}, "
        f"+{isolated - direct:.2f} ms)"
    )
    print(f"worker start (spawn, open, warm-up)  {start_ms:8.0f} ms")
    print(f"pixel -> LANDING_TARGET (solve + encode) median {solve_us:.1f} us")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
