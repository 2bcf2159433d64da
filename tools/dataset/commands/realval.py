"""`python -m tools.dataset realval`: the real-imagery validation flights, one per labelled site."""

from __future__ import annotations

import argparse
from pathlib import Path

from .common import add_flight_args, add_ortho_args, command_line, label_files

DESCRIPTION = None  # the --help text is the options alone


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The `realval` options."""
    add_ortho_args(p)
    p.add_argument("--out", type=Path, required=True, help="output folder (MP4s, manifest.csv, sites.csv)")
    p.add_argument("--seed", type=int, default=0, help="seed of the flight paths")
    add_flight_args(p)
    p.add_argument("--max-upsample", type=float, default=1.5, help="camera px vs image px, finest")


def main(args: argparse.Namespace) -> int:
    """Render the flights and their manifest; print how many."""
    from ..ortho_data import ValidationOptions, render_validation
    from ..videos import FlightOptions

    opts = ValidationOptions(
        flight=FlightOptions(seconds=args.seconds, fps=args.fps),
        max_upsample=args.max_upsample,
        seed=args.seed,
    )
    scenes = label_files(args, "validation")
    manifest = render_validation(args.out, scenes, opts, command_line())
    print(f"wrote {manifest} ({sum(len(s.sites) for s in scenes)} flights from {len(scenes)} images)")
    return 0
