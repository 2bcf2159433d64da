"""`python -m tools.sim profile`: how a model judges a scene height by height, without SITL.

For each seed's start point (the points `bench` starts from) and each height, the level nadir view
through payload's `Perception` (as `view`), scored against the scene's labels: the share of the
safe ground in view that payload calls unsafe (what makes a descent walk: the vehicle chases the
ground that is left), the share of the unsafe ground it calls safe (what could put it down on a
hazard), and where its landing pixel falls. A flight takes minutes; this takes seconds per height,
so it is the way to compare models on the close range of a descent before flying them.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict, dataclass
from pathlib import Path

from .common import fail, model_or_shipped, scene_for, start_point

DESCRIPTION = None  # the --help text is the options alone
DEFAULT_ALTS = (40.0, 30.0, 20.0, 12.0, 6.0)


@dataclass(frozen=True)
class HeightRow:
    """One height over all points: pixel shares (None when the views hold no such ground) and the
    landing pixels' outcomes (`landing_unsafe` counts a pixel off the scene too)."""

    alt_m: float
    views: int
    safe_called_unsafe: float | None
    unsafe_called_safe: float | None
    labels_unsafe: float
    payload_unsafe: float
    landing_safe: int
    landing_unsafe: int
    no_site: int


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The `profile` options."""
    p.add_argument(
        "--scene", default="procedural", help="as for fly (procedural, pad, survey:, ortho:, files)"
    )
    p.add_argument("--seeds", type=int, default=10, help="number of start points (bench's seeds)")
    p.add_argument("--first-seed", type=int, default=0, help="first seed")
    p.add_argument(
        "--alts",
        default=",".join(f"{a:g}" for a in DEFAULT_ALTS),
        help="comma-separated heights above the ground, m",
    )
    p.add_argument("--model", type=Path, help="model .tflite (default: the shipped model)")
    p.add_argument("--backend", default="auto", help="payload model.backend")
    p.add_argument("--json", type=Path, help="also write the rows here")


def _alts(spec: str) -> list[float]:
    """--alts as a list of heights > 0, or ValueError naming the option's value."""
    try:
        alts = [float(a) for a in spec.split(",") if a.strip()]
    except ValueError:
        raise ValueError(f"--alts {spec!r}: expected comma-separated heights in m, e.g. 30,12,6") from None
    bad = [a for a in alts if not a > 0]
    if not alts or bad:
        raise ValueError(f"--alts {spec!r}: every height must be > 0 m")
    return alts


def profile(poses: list[tuple[object, float, float]], alts: list[float], decide) -> list[HeightRow]:
    """One `HeightRow` per height over `poses` (scene, north, east); `decide(scene, n, e, alt)` is
    `view.judge`'s."""
    rows = []
    for alt in alts:
        safe_px = unsafe_px = safe_wrong = unsafe_wrong = 0
        labels_unsafe = payload_unsafe = 0.0
        outcome = {"safe": 0, "unsafe": 0, "none": 0}
        for scene, north, east in poses:
            r = decide(scene, north, east, alt)
            truth = r.truth_safe
            safe_px += int(truth.sum())
            unsafe_px += int((~truth).sum())
            safe_wrong += int((r.unsafe & truth).sum())
            unsafe_wrong += int((~r.unsafe & ~truth).sum())
            labels_unsafe += r.truth_unsafe_fraction
            payload_unsafe += r.unsafe_fraction
            if r.landing_px is None:
                outcome["none"] += 1
            else:
                outcome["safe" if r.landing_safe else "unsafe"] += 1
        n = len(poses)
        rows.append(
            HeightRow(
                alt,
                n,
                safe_wrong / safe_px if safe_px else None,
                unsafe_wrong / unsafe_px if unsafe_px else None,
                labels_unsafe / n,
                payload_unsafe / n,
                outcome["safe"],
                outcome["unsafe"],
                outcome["none"],
            )
        )
    return rows


def table(rows: list[HeightRow]) -> str:
    """The rows as a markdown table."""

    def pct(v: float | None) -> str:
        return "-" if v is None else f"{v:.0%}"

    lines = [
        "| height | views | labels unsafe | payload unsafe | safe ground called unsafe | "
        "unsafe ground called safe | landing pixel safe / unsafe / none |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r.alt_m:g} m | {r.views} | {pct(r.labels_unsafe)} | {pct(r.payload_unsafe)} | "
            f"{pct(r.safe_called_unsafe)} | {pct(r.unsafe_called_safe)} | "
            f"{r.landing_safe} / {r.landing_unsafe} / {r.no_site} |"
        )
    return "\n".join(lines)


def _poses(spec: str, seeds: range) -> list[tuple[object, float, float]]:
    """(scene, north, east) of each seed's start: a seeded scene (procedural, pad, survey) per seed,
    a fixed one (ortho:, files) built once."""
    per_seed = spec in ("procedural", "pad") or spec.startswith("survey:")
    fixed = None if per_seed else scene_for(spec, seeds[0])
    poses = []
    for s in seeds:
        scene = scene_for(spec, s) if per_seed else fixed
        poses.append((scene, *start_point(None, scene.name, s)))
    return poses


def main(args: argparse.Namespace) -> int:
    """Print the per-height table (and write --json); 2 with one line on bad input."""
    from payload.errors import PayloadError

    from .view import judge

    model = model_or_shipped(args.model)
    if not model.is_file():
        return fail("profile", f"model {model}: no such file")
    if args.seeds < 1:
        return fail("profile", f"--seeds must be >= 1, not {args.seeds}")
    try:
        alts = _alts(args.alts)
        poses = _poses(args.scene, range(args.first_seed, args.first_seed + args.seeds))
    except (ValueError, OSError) as exc:
        return fail("profile", str(exc))
    try:
        with judge(model, args.backend) as decide:
            rows = profile(poses, alts, decide)
    except (PayloadError, OSError) as exc:
        return fail("profile", str(exc))
    last = args.first_seed + args.seeds - 1
    where = f"{len(poses)} start points (seeds {args.first_seed}-{last})"
    print(f"{poses[0][0].name}, {model.name}, {where}, level nadir views:")
    print(table(rows))
    if args.json:
        report = {
            "scene": args.scene,
            "model": str(model),
            "points_ne": [(n, e) for _, n, e in poses],
            "rows": [asdict(r) for r in rows],
        }
        try:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(report, indent=1))
        except OSError as exc:
            return fail("profile", f"could not write {args.json}: {exc}")
        print(f"wrote {args.json}")
    return 0
