"""`python -m tools.sim bench`: many seeds, payload and control runs, one aggregate report."""

from __future__ import annotations

import argparse

from .common import add_common_args, fly_all

DESCRIPTION = None  # the --help text is the options alone


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The `bench` options."""
    p.add_argument("--seeds", type=int, required=True, help="how many seeds")
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument(
        "--autopilot", action="append", choices=("ardupilot", "px4"), help="repeatable (default: ardupilot)"
    )
    runs = p.add_mutually_exclusive_group()
    runs.add_argument("--no-control", action="store_true", help="skip the control runs")
    runs.add_argument(
        "--no-payload", action="store_true", help="fly only the control runs (beside a --no-control bench)"
    )
    add_common_args(p)


def main(args: argparse.Namespace) -> int:
    """Fly every seed on every autopilot, with payload (unless --no-payload) and without (unless
    --no-control)."""
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    runs = ([] if args.no_payload else [True]) + ([] if args.no_control else [False])
    return fly_all(args, args.autopilot or ["ardupilot"], seeds, runs, None)
