"""`python -m tools.dataset sites`: N safe and N unsafe validation sites of a scene (CSV)."""

from __future__ import annotations

import argparse

from .common import add_scene_args, add_site_args, single_scene

DESCRIPTION = None  # the --help text is the options alone


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The `sites` options."""
    add_site_args(p, out_help="sites CSV")
    add_scene_args(p)


def main(args: argparse.Namespace) -> int:
    """Pick the sites and write them; print how many."""
    from ..videos import pick_sites, write_sites

    sites = pick_sites(single_scene(args), args.count, args.radius, args.seed, args.safe_level)
    write_sites(args.out, sites)
    print(f"wrote {len(sites)} sites to {args.out}")
    return 0
