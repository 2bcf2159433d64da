"""`python -m tools.sim fly`: one scenario, with payload and/or the control run."""

from __future__ import annotations

import argparse

from .common import add_common_args, fly_all

DESCRIPTION = None  # the --help text is the options alone


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The `fly` options."""
    p.add_argument("--autopilot", choices=("ardupilot", "px4"), default="ardupilot")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--start", help="start point N,E in m from home (default: seeded random; a negative N: --start=-12,5)"
    )
    p.add_argument("--control", action="store_true", help="also fly the control run (no payload)")
    p.add_argument("--no-payload", action="store_true", help="fly only the control run")
    add_common_args(p)


def main(args: argparse.Namespace) -> int:
    """Fly the seed's scenario: payload, control or both."""
    runs = ([] if args.no_payload else [True]) + ([False] if args.control or args.no_payload else [])
    return fly_all(args, [args.autopilot], [args.seed], runs, args.start)
