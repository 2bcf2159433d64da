"""`python -m tools.sim summary`: one aggregate over several reports (e.g. benches run side by side)."""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

from .common import fail

DESCRIPTION = None  # the --help text is the options alone

COLUMNS = (  # (aggregate field, markdown header)
    ("flown", "flown"),
    ("errors", "errors"),
    ("touchdown_safe", "touchdown safe"),
    ("safe_rate", "safe rate"),
    ("clearance_m_median", "clearance median (m)"),
    ("horizontal_error_m_median", "error to chosen point median (m)"),
    ("time_to_land_s_median", "time to land median (s)"),
    ("target_lost_descent_total", "'Target Lost' in descents"),
    ("max_gap_s_descent_max", "max target gap in descent (s)"),
    ("payload_targets_sent_median", "payload targets sent (median)"),
    ("payload_inference_ms_median", "payload inference (ms, median)"),
    ("starved", "payload starved of CPU"),
    ("safe_rate_fed", "safe rate, payload fed"),
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The `summary` options."""
    p.add_argument("reports", nargs="+", type=Path, help="report JSON files of fly/bench")
    p.add_argument("--report", type=Path, help="write the merged report (all landings + aggregate) here")
    p.add_argument("--markdown", action="store_true", help="print the aggregate as a markdown table")
    p.add_argument(
        "--latest",
        action="store_true",
        help="keep only the last landing (in argument order) of each scene, autopilot, seed and run: "
        "a seed flown again replaces the earlier flight",
    )


def scene_group(rec: dict) -> str:
    """The scene a landing belongs to for the aggregate: its name without a trailing seed, plus the
    mount and the mission driver where they are not the defaults (fixed mount, pymavlink): flights
    that differ in those are not pooled."""
    name = re.sub(r":\d+$", "", str(rec.get("scene", "?")))
    for field, default in (("mount", "fixed"), ("mission", "pymavlink")):
        value = rec.get(field, default)
        if value != default:
            name += f"+{value}"
    return name


def markdown(aggregate: dict) -> str:
    """The aggregate as a markdown table, one row per scene and autopilot/run."""
    head = "| scene | autopilot/run | " + " | ".join(h for _, h in COLUMNS) + " |"
    rows = [head, "|" + "---|" * (len(COLUMNS) + 2)]
    for key, agg in aggregate.items():
        scene, group = key.split(" ", 1)
        rows.append(f"| {scene} | {group} | " + " | ".join(str(agg.get(f, "")) for f, _ in COLUMNS) + " |")
    return "\n".join(rows)


def main(args: argparse.Namespace) -> int:
    """Merge the reports' landings (grouped by scene, autopilot and run) and print the aggregate."""
    from ..metrics import aggregate

    landings: list[dict] = []
    for path in args.reports:
        try:
            rep = json.loads(path.read_text())
            landings += list(rep["landings"])
        except (OSError, ValueError, KeyError, TypeError) as exc:
            return fail(args.command, f"report {path}: not a tools.sim report ({exc})")
    if args.latest:
        key = ("scene", "autopilot", "seed")
        last = {(*(r.get(k) for k in key), bool(r.get("payload"))): r for r in landings}
        landings = list(last.values())
    by_scene: dict[str, list[dict]] = {}
    for rec in landings:
        by_scene.setdefault(scene_group(rec), []).append(rec)
    agg = {
        f"{scene} {group}": value
        for scene, recs in sorted(by_scene.items())
        for group, value in aggregate(recs).items()
    }
    if args.report:
        args.report.parent.mkdir(parents=True, exist_ok=True)
        merged = {"command": "summary", "landings": landings, "aggregate": agg}
        args.report.write_text(json.dumps(merged, indent=1))
    print(markdown(agg) if args.markdown else json.dumps(agg, indent=1))
    return 0
