"""`python -m tools.dataset sample`: the bundled sample flight (payload/data/sample.mp4 + .json)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..scene import procedural_scene
from .common import add_camera_args, add_flight_args, add_scene_args, command_line, options

DESCRIPTION = None  # the --help text is the options alone


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The `sample` options."""
    p.add_argument("--out", type=Path, default=Path("payload/data/sample.mp4"), help="MP4 path")
    p.add_argument("--seed", type=int, default=7, help="procedural terrain seed")
    add_flight_args(p)
    p.add_argument("--altitude", type=float, default=18.0, help="flight height above the terrain, m")
    p.add_argument("--square", type=int, default=96, help="side of the central square for the truth, px")
    add_camera_args(p, 640, 480)
    add_scene_args(p)


def main(args: argparse.Namespace) -> int:
    """Render the sample flight over the procedural terrain of --seed, and its truth JSON."""
    from ..videos import FlightOptions, render_sample

    labels, features, _, terrain = options(args)
    scene = procedural_scene(args.seed, terrain, labels, features)
    flight = FlightOptions(
        seconds=args.seconds, fps=args.fps, width=args.width, height=args.height, hfov_deg=args.hfov
    )
    info = render_sample(scene, args.out, flight, args.altitude, args.square, command_line(), args.seed)
    print(f"wrote {args.out} ({info['frames']} frames) and {Path(args.out).with_suffix('.json')}")
    return 0
