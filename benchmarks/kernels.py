"""Per-op time of the numpy kernels on a model (default: the paper's U-Net fixture at 512x512).

    python -m benchmarks.kernels [--model M] [--repeats N]
    OPENBLAS_NUM_THREADS=1 python -m benchmarks.kernels   # BLAS threads are fixed at numpy import

Loads with `payload.model.reader`, prepares every op with `payload.model.ops.prepare`, runs the ops
in order on a random input and prints, per op, the median ms over the repeats, plus the total and
the prepare (load-time) cost. Not a test: nothing here asserts a speed. Whole-backend comparisons
against LiteRT live in `benchmarks.inference`.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
FIXTURE = REPO / "tests" / "fixtures" / "models" / "unet_paper.tflite"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", type=Path, default=FIXTURE)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument(
        "--cpu-time",
        action="store_true",
        help="measure process CPU time instead of wall time (meaningful with OPENBLAS_NUM_THREADS=1; "
        "on a shared machine it excludes time spent waiting for a core)",
    )
    args = ap.parse_args(argv)

    from payload.model.ops import prepare
    from payload.model.reader import load_model

    graph = load_model(args.model)
    t0 = time.perf_counter()
    kernels = [prepare(op, graph) for op in graph.operators]
    prepare_ms = (time.perf_counter() - t0) * 1e3
    rng = np.random.default_rng(0)
    feeds = {}
    for t in graph.input_tensors():
        lo, hi = (-128, 128) if t.dtype == np.int8 else (0, 256)
        feeds[t.index] = rng.integers(lo, hi, t.shape).astype(t.dtype)

    clock = time.process_time if args.cpu_time else time.perf_counter
    times = np.zeros((args.repeats + 1, len(kernels)))
    for r in range(args.repeats + 1):  # the first pass warms caches and is dropped
        values = dict(feeds)
        values.update({t.index: t.data for t in graph.tensors if t.data is not None})
        for k, (op, kernel) in enumerate(zip(graph.operators, kernels, strict=True)):
            t0 = clock()
            outs = kernel([values[i] if i != -1 else None for i in op.inputs])
            times[r, k] = clock() - t0
            values.update(zip(op.outputs, outs, strict=True))
    med = np.median(times[1:], axis=0) * 1e3
    totals = times[1:].sum(axis=1) * 1e3

    threads = os.environ.get("OPENBLAS_NUM_THREADS", "-")
    what = "CPU time" if args.cpu_time else "wall time"
    print(f"model {args.model.name}: {len(kernels)} ops, OPENBLAS_NUM_THREADS={threads}, {what}")
    print(f"{'op':>4}  {'opcode':<16} {'input':<20} {'output':<20} {'ms':>8}")
    for k, op in enumerate(graph.operators):
        src = op.inputs[2] if op.opcode == "TRANSPOSE_CONV" else op.inputs[0]
        shape_in = "x".join(map(str, graph.tensors[src].shape))
        shape_out = "x".join(map(str, graph.tensors[op.outputs[0]].shape))
        print(f"{k:>4}  {op.opcode:<16} {shape_in:<20} {shape_out:<20} {med[k]:8.1f}")
    by_op: dict[str, float] = {}
    for op, m in zip(graph.operators, med, strict=True):
        by_op[op.opcode] = by_op.get(op.opcode, 0.0) + float(m)
    ranked = sorted(by_op.items(), key=lambda kv: -kv[1])
    print("per opcode (ms):", ", ".join(f"{k} {v:.1f}" for k, v in ranked))
    total = statistics.median(totals)
    print(f"total median {total:.1f} ms/frame (min {totals.min():.1f}); prepare {prepare_ms:.0f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
