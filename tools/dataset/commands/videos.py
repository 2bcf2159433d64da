"""`python -m tools.dataset videos`: validation flights that hold a site at the image centre."""

from __future__ import annotations

import argparse
from pathlib import Path

from .common import add_camera_args, add_flight_args, add_scene_args, add_site_args, single_scene

DESCRIPTION = None  # the --help text is the options alone


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The `videos` options."""
    add_site_args(p, out_help="folder for the MP4s and manifest.csv")
    p.add_argument("--sites", type=Path, default=None, help="sites CSV from `sites` (default: pick)")
    add_flight_args(p)
    p.add_argument("--min-distance", type=float, default=5.0, help="camera-to-site distance, m")
    p.add_argument("--max-distance", type=float, default=20.0, help="camera-to-site distance, m")
    p.add_argument("--min-tilt", type=float, default=45.0, help="camera tilt below horizon, degrees")
    p.add_argument("--max-tilt", type=float, default=90.0, help="camera tilt below horizon, degrees")
    add_camera_args(p, 640, 480)
    add_scene_args(p)


def main(args: argparse.Namespace) -> int:
    """Render one flight per site (given, or picked as `sites` would) and the manifest."""
    from ..videos import FlightOptions, pick_sites, read_sites, render_videos

    sites = read_sites(args.sites) if args.sites is not None else None  # a bad file fails before the scene
    scene = single_scene(args)
    if sites is None:
        sites = pick_sites(scene, args.count, args.radius, args.seed, args.safe_level)
    flight = FlightOptions(
        seconds=args.seconds,
        fps=args.fps,
        width=args.width,
        height=args.height,
        hfov_deg=args.hfov,
        min_distance_m=args.min_distance,
        max_distance_m=args.max_distance,
        min_tilt_deg=args.min_tilt,
        max_tilt_deg=args.max_tilt,
    )
    manifest = render_videos(scene, sites, args.out, flight, args.seed, args.safe_level)
    print(f"wrote {len(sites)} videos and {manifest}")
    return 0
