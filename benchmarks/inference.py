"""Inference benchmark: the paper's U-Net on the numpy emulator vs LiteRT REF and XNNPACK (1, 2 threads).

    python -m benchmarks.inference [--model M] [--repeats N] [--rounds R] [--markdown] [--profile]

Each backend runs in its own fresh subprocess so its peak RSS is its own. Prints median ms per
frame (the backend's invoke time), peak RSS, and the ratios numpy/XNNPACK and numpy/REF measured
in the same run. Not a test: nothing here asserts a speed.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
FIXTURE = REPO / "tests" / "fixtures" / "models" / "unet_paper.tflite"

# name -> (label, open_backend kwargs)
CONFIGS: dict[str, tuple[str, dict]] = {
    "numpy": ("numpy emulator, 1 BLAS thread", {"kind": "numpy", "threads": 1}),
    "numpy2": ("numpy emulator, 2 BLAS threads", {"kind": "numpy", "threads": 2}),
    "ref": ("LiteRT BUILTIN_REF", {"kind": "litert", "resolver": "ref", "threads": 1}),
    "xnnpack1": ("LiteRT XNNPACK, 1 thread", {"kind": "litert", "threads": 1}),
    "xnnpack2": ("LiteRT XNNPACK, 2 threads", {"kind": "litert", "threads": 2}),
}


def default_model() -> Path:
    """The shipped model when present (the paper's architecture), else the paper U-Net test fixture."""
    from payload.paths import default_model as shipped

    return shipped() if shipped().is_file() else FIXTURE


def worker(config: str, model: Path, repeats: int, warmup: int, profile: bool) -> dict:
    """Time one backend in this process; returns the JSON-able measurements."""
    import numpy as np

    from payload.model.backends import NumpyBackend, open_backend

    t0 = time.perf_counter()
    kwargs = dict(CONFIGS[config][1])
    if config.startswith("numpy") and profile:
        backend = NumpyBackend(model, profile=True, threads=kwargs["threads"])
    else:
        backend = open_backend(model, **kwargs)
    load_ms = (time.perf_counter() - t0) * 1e3
    rng = np.random.default_rng(0)
    shape = backend.input.shape
    # structured input: a gradient with noise, like a grayscale frame
    ramp = np.linspace(0, 255, shape[-2], dtype=np.float32)[None, :, None]
    noise = rng.normal(0, 20, shape).astype(np.float32)
    frame = np.clip(ramp + noise, 0, 255).astype(backend.input.dtype)
    for _ in range(warmup):
        backend.infer(frame)
    times = []
    per_op: dict[str, float] = {}
    for _ in range(repeats):
        times.append(backend.infer(frame).invoke_ms)
        if config.startswith("numpy") and profile:
            for op, ms in zip(backend.graph.operators, backend.executor.op_ms, strict=True):
                per_op[op.opcode] = per_op.get(op.opcode, 0.0) + ms / repeats
    peak_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return {
        "config": config,
        "detail": getattr(backend, "detail", backend.name),
        "load_ms": load_ms,
        "times_ms": times,
        "median_ms": statistics.median(times),
        "best_ms": min(times),
        "peak_rss_mb": peak_kb / 1024,
        "per_op_ms": per_op,
    }


def measure(config: str, model: Path, repeats: int, warmup: int, profile: bool) -> dict:
    """Run `worker` in a fresh interpreter and return its measurements."""
    cmd = [
        sys.executable, "-m", "benchmarks.inference", "--worker", config, "--model", str(model),
        "--repeats", str(repeats), "--warmup", str(warmup),
    ] + (["--profile"] if profile else [])  # fmt: skip
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), env.get("PYTHONPATH", "")) if p)
    out = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, env=env)
    if out.returncode != 0:
        tail = out.stderr.strip().splitlines()[-1:] or ["(no output)"]
        return {"config": config, "error": tail[0]}
    return json.loads(out.stdout.strip().splitlines()[-1])


def merge(old: dict | None, new: dict) -> dict:
    """One backend's measurements over several rounds: all times, the worst peak RSS."""
    if old is None or "error" in old or "error" in new:
        return new if old is None or "error" in new else old
    times = old["times_ms"] + new["times_ms"]
    per_op = {k: (old["per_op_ms"].get(k, 0.0) + v) / 2 for k, v in new["per_op_ms"].items()}
    return old | {
        "times_ms": times,
        "median_ms": statistics.median(times),
        "best_ms": min(times),
        "peak_rss_mb": max(old["peak_rss_mb"], new["peak_rss_mb"]),
        "per_op_ms": per_op,
    }


def ratios(results: dict[str, dict]) -> dict[str, float]:
    """The faster numpy config's median over each LiteRT backend's median, where both ran."""
    numpy_runs = [r["median_ms"] for n, r in results.items() if n.startswith("numpy") and "median_ms" in r]
    if not numpy_runs:
        return {}
    base = min(numpy_runs)
    return {
        f"numpy/{name}": base / r["median_ms"]
        for name, r in results.items()
        if not name.startswith("numpy") and "median_ms" in r
    }


def markdown(results: dict[str, dict], model: Path, repeats: int) -> str:
    frames = max((len(r.get("times_ms", ())) for r in results.values()), default=repeats)
    lines = [
        f"Model `{model.name}`, median of {frames} timed frames per backend, fresh processes.",
        "",
        "| backend | median ms/frame | best ms/frame | peak RSS (MB) | faster numpy / this (medians) |",
        "|---|---:|---:|---:|---:|",
    ]
    rs = ratios(results)
    for name, r in results.items():
        label = CONFIGS[name][0]
        if "error" in r:
            lines.append(f"| {label} | failed: {r['error']} | | | |")
            continue
        ratio = f"{rs[f'numpy/{name}']:.2f}" if f"numpy/{name}" in rs else ""
        lines.append(
            f"| {label} | {r['median_ms']:.1f} | {r['best_ms']:.1f} | {r['peak_rss_mb']:.0f} | {ratio} |"
        )
    return "\n".join(lines)


def text(results: dict[str, dict], model: Path, repeats: int) -> str:
    frames = max((len(r.get("times_ms", ())) for r in results.values()), default=repeats)
    lines = [f"model {model} (median of {frames} frames per backend)"]
    for name, r in results.items():
        if "error" in r:
            lines.append(f"  {CONFIGS[name][0]:31s} FAILED: {r['error']}")
            continue
        lines.append(
            f"  {CONFIGS[name][0]:31s} {r['median_ms']:9.1f} ms/frame (best {r['best_ms']:.1f})"
            f"   peak RSS {r['peak_rss_mb']:5.0f} MB   (load {r['load_ms']:.0f} ms)"
        )
    for key, value in ratios(results).items():
        lines.append(f"  ratio {key}: {value:.2f}")
    return "\n".join(lines)


def profile_text(result: dict, label: str) -> str:
    per_op = result.get("per_op_ms") or {}
    total = sum(per_op.values()) or 1.0
    lines = [f"{label}: time per op type (mean ms/frame):"]
    for op, ms in sorted(per_op.items(), key=lambda kv: -kv[1]):
        lines.append(f"  {op:24s} {ms:9.1f} ms  {100 * ms / total:5.1f} %")
    return "\n".join(lines)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m benchmarks.inference", description=__doc__.splitlines()[0])
    p.add_argument("--model", type=Path, default=None, help="a .tflite (default: the paper U-Net 512x512)")
    p.add_argument("--repeats", type=int, default=10, help="timed frames per backend (default 10)")
    p.add_argument("--warmup", type=int, default=1, help="untimed frames first (default 1)")
    p.add_argument("--rounds", type=int, default=1, help="interleaved rounds over the backends (default 1)")
    p.add_argument(
        "--backends", default=",".join(CONFIGS), help=f"comma-separated subset of {','.join(CONFIGS)}"
    )
    p.add_argument("--markdown", action="store_true", help="print a Markdown table")
    p.add_argument("--json", action="store_true", help="print all measurements as JSON")
    p.add_argument("--profile", action="store_true", help="also time each op of the numpy backend")
    p.add_argument("--worker", choices=list(CONFIGS), help=argparse.SUPPRESS)
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    model = (args.model or default_model()).resolve()
    if args.worker:
        print(json.dumps(worker(args.worker, model, args.repeats, args.warmup, args.profile)))
        return 0
    if not model.is_file():
        print(f"benchmarks.inference: error: model {model}: no such file", file=sys.stderr)
        return 2
    if args.repeats < 1 or args.rounds < 1:
        print("benchmarks.inference: error: --repeats and --rounds must be >= 1", file=sys.stderr)
        return 2
    names = [n.strip() for n in args.backends.split(",") if n.strip()]
    unknown = [n for n in names if n not in CONFIGS]
    if unknown:
        print(f"benchmarks.inference: error: unknown backend {unknown[0]!r} ({','.join(CONFIGS)})",
              file=sys.stderr)  # fmt: skip
        return 2
    results: dict[str, dict] = {}
    for _ in range(args.rounds):  # rounds interleave the backends, so a load spike hits all of them
        for n in names:
            results[n] = merge(results.get(n), measure(n, model, args.repeats, args.warmup, args.profile))
    if args.json:
        print(json.dumps({"model": str(model), "results": results, "ratios": ratios(results)}, indent=2))
    elif args.markdown:
        print(markdown(results, model, args.repeats))
    else:
        print(text(results, model, args.repeats))
    for name in ("numpy", "numpy2"):
        if args.profile and not args.json and "median_ms" in results.get(name, {}):
            print()
            print(profile_text(results[name], CONFIGS[name][0]))
    return 0 if all("error" not in r for r in results.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
