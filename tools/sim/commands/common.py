"""What `fly` and `bench` share: their options, the checks before a flight, and the flights and report."""

from __future__ import annotations

import argparse
import importlib.util
import json
import re
import sys
from pathlib import Path

import numpy as np

PROG = "python -m tools.sim"


def scene_for(spec: str, seed: int):
    """The scene named by --scene (see its help) for `seed`."""
    from .. import scene as sc

    if spec == "procedural":
        return sc.procedural(seed)
    if spec == "pad":
        return sc.bright_pad_scene(seed, pad_centre_ne=sc.random_pad_centre(seed))
    if spec.startswith("survey:"):
        return sc.survey(Path(spec[len("survey:") :]), seed)
    if spec.startswith("ortho:"):
        return sc.ortho(Path(spec[len("ortho:") :]))
    parts = spec.split(",")
    if len(parts) == 3:
        return sc.from_files(Path(parts[0]), Path(parts[1]), float(parts[2]))
    raise ValueError(
        f"--scene {spec!r}: expected procedural, pad, survey:CLOUD.laz, ortho:LABELS.json or "
        "IMAGE.png,MASK.png,METRES_PER_PIXEL"
    )


def model_or_shipped(model: Path | None) -> Path:
    """--model, or the shipped model as payload itself finds it (`payload.paths.default_model`)."""
    from payload.paths import default_model

    return model if model is not None else default_model()


def start_point(spec: str | None, scene_name: str, seed: int) -> tuple[float, float]:
    """--start N,E, or a seeded random point within 30 m of home (pad scene: home itself)."""
    if spec:
        n, e = (float(x) for x in spec.split(","))
        return n, e
    if scene_name.startswith("pad:"):
        return 0.0, 0.0
    rng = np.random.default_rng(10_000 + seed)
    return tuple(float(x) for x in np.round(rng.uniform(-30.0, 30.0, 2), 1))  # type: ignore[return-value]


def add_common_args(p: argparse.ArgumentParser) -> None:
    """The scene, payload, SITL and report options of both verbs."""
    p.add_argument(
        "--scene",
        default="procedural",
        help="procedural (tools.dataset terrain of the seed), pad (one bright safe pad), or "
        "survey:CLOUD.laz (a real survey, geometric labels), ortho:LABELS.json (a real orthophoto with "
        "its hand-drawn labels, tools/realdata/labels), or IMAGE.png,MASK.png,METRES_PER_PIXEL "
        "(top-down image + 255=safe mask, home at centre)",
    )
    p.add_argument("--alt", type=float, default=12.0, help="hover altitude above home, m")
    p.add_argument("--hover", type=float, default=6.0, help="hover time at the start point before landing, s")
    p.add_argument("--model", type=Path, help="model .tflite for payload (default: the shipped model)")
    p.add_argument(
        "--gimbal",
        nargs="?",
        const=-90.0,
        type=float,
        metavar="PITCH_DEG",
        help="camera on a self-stabilising gimbal (ArduPilot mount, BrushlessPWM) pointed PITCH_DEG "
        "(default -90: straight down) instead of the fixed nadir mount; the camera renders from the "
        "attitude the autopilot reports for it (GIMBAL_DEVICE_ATTITUDE_STATUS); ArduPilot only",
    )
    p.add_argument(
        "--home-heading",
        type=float,
        metavar="DEG",
        help="the vehicle's heading at home, degrees (ArduPilot: SITL's --home at its default place; "
        "default: SITL's own, 353); a heading far from north shows frame mistakes in the targets",
    )
    p.add_argument(
        "--land-timeout",
        type=float,
        default=120.0,
        metavar="S",
        help="a landing not done this long after the switch to land is a failed flight (PX4 precision "
        "landing searches and retries while payload has no site)",
    )
    p.add_argument("--backend", default="auto", help="payload model.backend")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="extra payload config override (repeatable)",
    )
    p.add_argument(
        "--sitl",
        type=Path,
        help="arducopter binary (default $PAYLOAD_SIM_ARDUCOPTER or ../shared/sitl/arducopter)",
    )
    p.add_argument(
        "--px4",
        type=Path,
        help="PX4 folder with bin/px4 and etc/ (default $PAYLOAD_SIM_PX4 or ../shared/px4)",
    )
    p.add_argument(
        "--mission",
        choices=("pymavlink", "mavsdk"),
        default="pymavlink",
        help="who flies the mission steps: the harness's pymavlink link (default) or MAVSDK on a "
        "link of its own (needs the mavsdk extra)",
    )
    p.add_argument("--report", type=Path, help="write the report JSON here")
    p.add_argument("--pictures", type=Path, help="folder for the top-down PNGs (default: beside the report)")
    p.add_argument("--keep-logs", type=Path, help="copy SITL and payload logs into this folder")
    p.add_argument("-v", "--verbose", action="store_true")


def picture_name(scene: str, autopilot: str, seed: int, with_payload: bool) -> str:
    """`sim-SCENE-AUTOPILOT-SEED-payload|control.png` (the scene's name without its seed, in file-name
    characters): benches of different scenes can share a pictures folder."""
    kind = re.sub(r"[^A-Za-z0-9_.-]+", "_", re.sub(r":\d+$", "", scene)).strip("_")
    return f"sim-{kind}-{autopilot}-{seed}-{'payload' if with_payload else 'control'}.png"


def fail(command: str, message: str) -> int:
    """Print `python -m tools.sim COMMAND: error: MESSAGE` (one line); the exit status 2."""
    print(f"{PROG} {command}: error: {message}", file=sys.stderr)
    return 2


def fly_all(
    args: argparse.Namespace,
    autopilots: list[str],
    seeds: list[int],
    runs: list[bool],
    start_spec: str | None,
) -> int:
    """Fly every (seed, autopilot, with payload or not) from --start `start_spec` (None: seeded) and print
    and write the report; the exit status (0 all flown, 1 a flight failed, 2 with one line on bad input)."""
    from ..autopilot import missing_reason
    from ..harness import Scenario, fly
    from ..picture import draw

    if args.gimbal is not None:
        if "px4" in autopilots:
            return fail(args.command, "--gimbal: only ArduPilot has a simulated gimbal here (not PX4)")
        if not -90.0 <= args.gimbal <= 0.0:
            return fail(args.command, f"--gimbal {args.gimbal:g}: the pitch must lie in [-90, 0] degrees")
    if args.home_heading is not None and "px4" in autopilots:
        return fail(args.command, "--home-heading: ArduPilot only (PX4 SIH takes its home from parameters)")
    for ap in autopilots:
        reason = missing_reason(ap, args.sitl if ap == "ardupilot" else args.px4)
        if reason:
            return fail(args.command, reason)
    if args.mission == "mavsdk" and importlib.util.find_spec("mavsdk") is None:
        return fail(args.command, "--mission mavsdk needs the mavsdk package (pip install 'payload[mavsdk]')")
    if args.model is not None and not args.model.is_file():
        return fail(args.command, f"model {args.model} not found")
    pictures = args.pictures or (args.report.parent if args.report else None)
    landings = []
    for seed in seeds:
        try:
            scene = scene_for(args.scene, seed)
            start = start_point(start_spec, scene.name, seed)
        except ValueError as exc:
            return fail(args.command, str(exc))
        for ap in autopilots:
            for with_payload in runs:
                sc = Scenario(
                    scene=scene,
                    autopilot=ap,
                    seed=seed,
                    start_ne=start,
                    alt_m=args.alt,
                    hover_s=args.hover,
                    payload=with_payload,
                    model=args.model,
                    backend=args.backend,
                    payload_sets=tuple(args.set),
                    sitl_path=args.sitl,
                    px4_path=args.px4,
                    keep=args.keep_logs,
                    gimbal_pitch_deg=args.gimbal,
                    home_heading_deg=args.home_heading,
                    land_timeout_s=args.land_timeout,
                    mission=args.mission,
                )
                rec = fly(sc)
                landings.append(rec)
                summary = (
                    ("error: " + rec["error"])
                    if "error" in rec
                    else (
                        f"{'safe' if rec['touchdown_safe'] else 'UNSAFE'} "
                        f"clearance {rec['clearance_m']:.2f} m, "
                        f"error to chosen point {rec.get('horizontal_error_m')} m, "
                        f"{rec['time_to_land_s']} s, target lost {rec['target_lost_count']}"
                    )
                )
                print(f"{ap} seed {seed} {'payload' if with_payload else 'control'}: {summary}", flush=True)
                write_report(args, landings)  # after each landing: an interrupted bench keeps them
                if pictures is not None and "error" not in rec:
                    draw(
                        scene,
                        rec,
                        pictures / picture_name(scene.name, ap, seed, with_payload),
                    )
    report = write_report(args, landings)
    print(json.dumps(report["aggregate"], indent=1))
    return 0 if all("error" not in r for r in landings) else 1


def write_report(args: argparse.Namespace, landings: list[dict]) -> dict:
    """The report of the landings so far; written to --report (replaced whole, never half-written)."""
    from ..metrics import aggregate

    report = {
        "command": args.command,
        "scene": args.scene,
        "mount": "fixed" if args.gimbal is None else "gimbal",
        "landings": landings,
        "aggregate": aggregate(landings),
    }
    if args.report:
        args.report.parent.mkdir(parents=True, exist_ok=True)
        tmp = args.report.with_name(args.report.name + ".tmp")
        tmp.write_text(json.dumps(report, indent=1))
        tmp.replace(args.report)
    return report
