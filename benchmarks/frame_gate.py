"""Frame-gate benchmark: how often the gate rejects real ground, and that it rejects degenerate frames.

    python -m benchmarks.frame_gate [--real ../shared/data/real] [--views 40] [--seed 0]
    python -m benchmarks.frame_gate --manifest validation.csv [--max-frames 300]

Default mode: oblique camera views of real imagery (the orthophotos and drone frames under
`--real`: random crops, perspective-warped as a tilted gimbal camera sees a ground plane, 640x480
and 1280x720, JPEG-recompressed at quality 50-90), plus every frame of the bundled sample flight.
Prints the percentiles of each gate statistic, the rejection rate per source with the reasons,
and the rejection rate of degenerate frames (black, white, grey, stripes, noise, blurred, damaged,
torn: must be 100 %). The real views are all counted as "should pass": ground, roofs, water and
trees alike are pictures the model can judge (unsafe or not is the model's job, not the gate's).

Manifest mode: the `payload validate` manifest (CSV/TOML of labelled videos); every frame of every
video through the gate (with the frozen-frame clock on the video's timestamps), the per-video
rejection rate and the totals split by safe / unsafe sites. Target: < 1 % of the frames of safe
sites rejected.
Not a test: nothing here asserts; `tests/perception/test_frame_gate.py` asserts the same on a
small fixed set.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from dataclasses import fields
from pathlib import Path

import cv2
import numpy as np

from payload.config import FrameGateConfig, load_config
from payload.perception.frame_gate import FrameGate, FrameStats, frame_stats, judge, work_gray

REAL = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "real"
SAMPLE = Path(__file__).resolve().parents[1] / "payload" / "data" / "sample.mp4"
SIZES = ((640, 480), (1280, 720))
WATER = {"detectree/ortho.tif"}  # half of it is open lake water, flat in the 8-bit ortho
MAX_UPSCALE = 2.5  # a view never magnifies its source more than this (a 0.5 m/px ortho is no 5 cm/px camera)


def real_images(root: Path) -> list[Path]:
    """The RGB rasters under `root` (orthophotos and drone frames; masks excluded)."""
    out = []
    for p in sorted(root.rglob("*")):
        if p.suffix.lower() in (".tif", ".png", ".jpg") and "response" not in p.name:
            out.append(p)
    return out


def oblique_view(img: np.ndarray, rng: np.random.Generator, size: tuple[int, int]) -> np.ndarray:
    """A tilted-camera view of a random patch of `img` (a ground plane), JPEG-recompressed."""
    h, w = img.shape[:2]
    lo = min(max(0.25 * min(h, w), size[0] / MAX_UPSCALE), min(h, w))  # a camera, not a magnifier
    side = int(rng.uniform(lo, max(lo, 0.9 * min(h, w))))
    x0 = int(rng.integers(0, w - side + 1))
    y0 = int(rng.integers(0, h - side + 1))
    tilt = rng.uniform(0.0, 0.35)  # the far edge shrinks by up to 35 % (about 30 deg off nadir)
    shift = tilt * side / 2
    src = np.float32([[x0 + shift, y0], [x0 + side - shift, y0], [x0 + side, y0 + side], [x0, y0 + side]])
    angle = rng.uniform(0, 2 * np.pi)
    c = np.float32([x0 + side / 2, y0 + side / 2])
    rot = np.float32([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    src = (src - c) @ rot.T + c
    src[:, 0] = np.clip(src[:, 0], 0, w - 1)
    src[:, 1] = np.clip(src[:, 1], 0, h - 1)
    W, H = size
    dst = np.float32([[0, 0], [W - 1, 0], [W - 1, H - 1], [0, H - 1]])
    view = cv2.warpPerspective(img, cv2.getPerspectiveTransform(src, dst), (W, H), flags=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".jpg", view, [cv2.IMWRITE_JPEG_QUALITY, int(rng.integers(50, 91))])
    return cv2.imdecode(buf, cv2.IMREAD_COLOR) if ok else view


def load_rgb(path: Path) -> np.ndarray | None:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None or min(img.shape[:2]) < 64:
        return None
    return img


def real_views(root: Path, views: int, seed: int) -> dict[str, list[np.ndarray]]:
    """source name -> its oblique views."""
    rng = np.random.default_rng(seed)
    out: dict[str, list[np.ndarray]] = {}
    for p in real_images(root):
        img = load_rgb(p)
        if img is not None:
            sizes = [s for s in SIZES if s[0] / MAX_UPSCALE <= min(img.shape[:2])] or [SIZES[0]]
            out[p.relative_to(root).as_posix()] = [
                oblique_view(img, rng, sizes[i % len(sizes)]) for i in range(views)
            ]
    return out


def video_frames(path: Path, max_frames: int | None = None) -> list[tuple[float, np.ndarray]]:
    cap = cv2.VideoCapture(str(path))
    fps = cap.get(cv2.CAP_PROP_FPS) or 30.0
    out = []
    while max_frames is None or len(out) < max_frames:
        ok, f = cap.read()
        if not ok:
            break
        out.append((len(out) / fps, f))
    cap.release()
    return out


def degenerate_frames(
    rng: np.random.Generator, w: int = 640, h: int = 480, base: np.ndarray | None = None
) -> dict[str, np.ndarray]:
    """One of each kind of frame the gate must reject (`base`: a real frame to damage or blur)."""
    g = np.full((h, w, 3), 128, np.uint8)
    x = np.arange(w)[None, :, None]
    y = np.arange(h)[:, None, None]
    out = {
        "black": np.zeros((h, w, 3), np.uint8),
        "near-black": rng.integers(0, 9, (h, w, 3), dtype=np.uint8),
        "white": np.full((h, w, 3), 255, np.uint8),
        "grey": g,
        "grey+noise": np.clip(g + rng.normal(0, 2, g.shape), 0, 255).astype(np.uint8),
        "v-stripes": np.broadcast_to(np.where((x // 8) % 2, 200, 40), (h, w, 3)).astype(np.uint8),
        "h-stripes": np.broadcast_to(np.where((y // 8) % 2, 200, 40), (h, w, 3)).astype(np.uint8),
        "noise": rng.integers(0, 256, (h, w, 3), dtype=np.uint8),
    }
    if base is not None:
        base = cv2.resize(base, (w, h), interpolation=cv2.INTER_AREA)
        out["blurred"] = cv2.GaussianBlur(base, (0, 0), w / 16)  # a defocused lens
        if w >= 320:  # 10 px at 640: no longer severe at the fuzz test's tiny sizes
            out["blurred-mild"] = cv2.GaussianBlur(base, (0, 0), w / 64)
        half = base.copy()
        half[h // 3 :] = (90, 160, 90)  # half-decoded: the rest of the frame a flat fill
        out["half-decoded"] = half
        blocks = base.copy()
        for by in range(0, h, 48):  # two thirds of the macroblock rows smeared flat
            if (by // 48) % 3 != 2:
                blocks[by : by + 48] = blocks[by : by + 48].mean(axis=(0, 1)).astype(np.uint8)
        out["flat-blocks"] = blocks
    return out


def percentiles_table(stats: list[FrameStats]) -> str:
    names = [f.name for f in fields(FrameStats)]
    qs = (0.1, 1, 5, 50, 95, 99, 99.9)
    lines = ["| statistic | " + " | ".join(f"p{q}" for q in qs) + " |", "|---" * (len(qs) + 1) + "|"]
    for n in names:
        v = np.array([getattr(s, n) for s in stats])
        lines.append(f"| {n} | " + " | ".join(f"{np.percentile(v, q):.3g}" for q in qs) + " |")
    return "\n".join(lines)


def gate_frames(frames: list[np.ndarray], cfg: FrameGateConfig) -> tuple[list[FrameStats], Counter]:
    stats, reasons = [], Counter()
    for f in frames:
        s = frame_stats(work_gray(f), cfg.dark_level, cfg.bright_level)
        stats.append(s)
        reasons[judge(s, cfg) or "pass"] += 1
    return stats, reasons


def run_real(args: argparse.Namespace, cfg: FrameGateConfig) -> int:
    sources = real_views(Path(args.real), args.views, args.seed)
    if SAMPLE.exists():
        sources["payload/data/sample.mp4 (every frame)"] = [f for _, f in video_frames(SAMPLE)]
    if not sources:
        print(f"frame_gate: error: no real imagery under {args.real}", file=sys.stderr)
        return 2
    all_stats: list[FrameStats] = []
    total = rejected = water_total = water_rejected = 0
    print("| source | frames | rejected | reasons |\n|---|---:|---:|---|")
    for name, frames in sources.items():
        stats, reasons = gate_frames(frames, cfg)
        n_bad = sum(v for k, v in reasons.items() if k != "pass")
        if name in WATER:  # not ground: counted apart
            water_total += len(frames)
            water_rejected += n_bad
        else:
            all_stats += stats
            total += len(frames)
            rejected += n_bad
        why = ", ".join(f"{k} {v}" for k, v in reasons.items() if k != "pass") or "-"
        print(f"| {name} | {len(frames)} | {n_bad} | {why} |")
    pct = 100 * rejected / max(total, 1)
    print(f"\nreal ground frames rejected: {rejected} of {total} = {pct:.2f} % (target < 1 %)")
    if water_total:
        print(
            f"mostly-water views ({', '.join(sorted(WATER))}): {water_rejected} of {water_total} rejected "
            "(a flat, quantised lake surface: not landable, rejecting it is on the safe side)"
        )
    print()
    print("statistics of the real ground views (the water views left out):\n")
    print(percentiles_table(all_stats))
    rng = np.random.default_rng(args.seed)
    bad_total = bad_rejected = 0
    rows = []
    for i in range(args.degenerate):
        for kind, f in degenerate_frames(rng, base=sources[list(sources)[i % len(sources)]][0]).items():
            r = judge(frame_stats(work_gray(f), cfg.dark_level, cfg.bright_level), cfg)
            bad_total += 1
            bad_rejected += bool(r)
            if i == 0:
                rows.append(f"| {kind} | {r or 'PASSED (gate miss)'} |")
    print("\n| degenerate frame | gate says |\n|---|---|\n" + "\n".join(rows))
    print(
        f"\ndegenerate frames rejected: {bad_rejected} of {bad_total} "
        f"= {100 * bad_rejected / bad_total:.2f} % (target 100 %)"
    )
    return 0


def run_manifest(args: argparse.Namespace, cfg: FrameGateConfig) -> int:
    from payload.errors import InputError
    from payload.perception.validation import load_manifest

    try:
        entries = load_manifest(args.manifest)
    except InputError as exc:
        print(f"frame_gate: error: {exc}", file=sys.stderr)
        return 2
    split = {True: [0, 0], False: [0, 0]}  # label -> [frames, rejected]
    print("| video | label | frames | rejected | % | reasons |\n|---|---|---:|---:|---:|---|")
    for e in entries:
        gate = FrameGate(cfg)
        frames = video_frames(Path(e.video), args.max_frames)
        for t, f in frames:
            gate.check(f, t)
        n_bad = sum(gate.rejected.values())
        split[e.safe][0] += len(frames)
        split[e.safe][1] += n_bad
        pct = 100 * n_bad / len(frames) if frames else 0.0
        why = ", ".join(f"{k} {v}" for k, v in gate.rejected.items()) or "-"
        label = "safe" if e.safe else "unsafe"
        print(f"| {e.video} | {label} | {len(frames)} | {n_bad} | {pct:.2f} | {why} |")
    for label, (n, bad) in split.items():
        if n:
            name = "safe" if label else "unsafe"
            target = " (target < 1 %)" if label else ""
            print(f"{name} sites: {bad} of {n} frames rejected = {100 * bad / n:.2f} %{target}")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--real", default=str(REAL), help="folder of real imagery (default ../shared/data/real)")
    ap.add_argument("--views", type=int, default=40, help="oblique views per real image")
    ap.add_argument("--degenerate", type=int, default=20, help="rounds of degenerate frames")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--manifest", help="a `payload validate` manifest: per-video rejection rates instead")
    ap.add_argument("--max-frames", type=int, default=None, help="frames per video (manifest mode)")
    ap.add_argument("--config", help="a payload TOML config whose [frame_gate] to use")
    args = ap.parse_args(argv)
    cfg = load_config(args.config).frame_gate
    return run_manifest(args, cfg) if args.manifest else run_real(args, cfg)


if __name__ == "__main__":
    sys.exit(main())
