"""`python -m tools.dataset ortho`: an image/mask data set from hand-labelled real orthophotos."""

from __future__ import annotations

import argparse
from pathlib import Path

from .common import add_ortho_args, command_line, label_files

DESCRIPTION = None  # the --help text is the options alone


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The `ortho` options."""
    add_ortho_args(p)
    p.add_argument("--out", type=Path, required=True, help="output folder (images/, masks/, index.csv)")
    p.add_argument("--count", type=int, default=1000, help="number of image/mask pairs")
    p.add_argument("--seed", type=int, default=0, help="seed of everything random")
    p.add_argument("--split", choices=("train", "validation"), default="train", help="split to use")
    p.add_argument("--max-upsample", type=float, default=2.0, help="camera px vs image px, finest")
    p.add_argument("--max-gsd", type=float, default=0.3, help="coarsest ground resolution, m/px")
    p.add_argument("--max-deflection", type=float, default=40.0, help="largest angle from nadir, degrees")
    p.add_argument("--test-fraction", type=float, default=0.1, help="share of images in the test split")


def main(args: argparse.Namespace) -> int:
    """Render the pairs; print how many, from how many images, and their mean safe fraction."""
    from ..ortho_data import OrthoBuildOptions, build_ortho

    opts = OrthoBuildOptions(
        count=args.count,
        seed=args.seed,
        max_upsample=args.max_upsample,
        max_gsd_m=args.max_gsd,
        max_deflection_deg=args.max_deflection,
        test_fraction=args.test_fraction,
    )
    scenes = label_files(args, args.split)
    rows = build_ortho(args.out, scenes, opts, command_line())
    safe = sum(r["safe_fraction"] for r in rows) / len(rows)
    print(f"wrote {len(rows)} pairs from {len(scenes)} images to {args.out} (mean safe fraction {safe:.2f})")
    return 0
