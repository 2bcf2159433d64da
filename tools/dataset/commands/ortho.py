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
    p.add_argument(
        "--aim-at",
        type=lambda v: tuple(w.strip() for w in v.split(",") if w.strip()),
        default=(),
        metavar="WORDS",
        help="comma-separated words: aim at the unsafe regions whose reason names one (e.g. roof,house); "
        "every label file given must have one",
    )
    p.add_argument("--aim-at-share", type=float, default=0.5, help="share of views aimed as --aim-at says")
    p.add_argument("--test-fraction", type=float, default=0.1, help="share of images in the test split")
    p.add_argument(
        "--mark-default",
        action="store_true",
        help="write 64 (still unsafe) instead of 0 where no polygon was drawn, so that `tools.model "
        "train --default-weight` can trust the label file's default less than the labeller's polygons",
    )
    p.add_argument(
        "--colour",
        action="store_true",
        help="RGB images (random white balance and saturation, then the camera effects) for a colour model",
    )


def main(args: argparse.Namespace) -> int:
    """Render the pairs; print how many, from how many images, and their mean safe fraction."""
    from ..ortho_data import OrthoBuildOptions, build_ortho

    if not 0.0 <= args.aim_at_share <= 1.0:
        raise ValueError(f"--aim-at-share must be within 0..1, got {args.aim_at_share}")
    opts = OrthoBuildOptions(
        count=args.count,
        seed=args.seed,
        max_upsample=args.max_upsample,
        max_gsd_m=args.max_gsd,
        max_deflection_deg=args.max_deflection,
        test_fraction=args.test_fraction,
        aim_words=args.aim_at,
        aim_words_share=args.aim_at_share,
        mark_default=args.mark_default,
        colour=args.colour,
    )
    scenes = label_files(args, args.split)
    rows = build_ortho(args.out, scenes, opts, command_line())
    safe = sum(r["safe_fraction"] for r in rows) / len(rows)
    print(f"wrote {len(rows)} pairs from {len(scenes)} images to {args.out} (mean safe fraction {safe:.2f})")
    return 0
