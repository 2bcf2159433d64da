"""`python -m tools.dataset label`: a survey's points with their geometric labels (npz)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..scene import SurveySlices
from .common import add_scene_args, options

DESCRIPTION = None  # the --help text is the options alone


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The `label` options."""
    p.add_argument("survey", type=Path, metavar="SURVEY", help="LAS/LAZ/PLY/OBJ survey")
    p.add_argument(
        "--out",
        type=Path,
        required=True,
        help="POINTS.npz with xyz, verticality, surface_variation, override, label (1 = safe)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the surface resampling")
    add_scene_args(p)


def main(args: argparse.Namespace) -> int:
    """Label every chunk of the survey and write them as one point set; print its size and safe share."""
    import numpy as np

    from ..labels import LabelledPoints

    labels, features, survey, _ = options(args)
    slices = SurveySlices(args.survey, survey, labels, features, args.seed)
    parts = list(slices)
    if not parts:
        raise ValueError(f"{args.survey}: not enough points to label")
    merged = LabelledPoints(
        *(np.concatenate([getattr(s.points, f) for s in parts]) for f in vars(parts[0].points))
    )
    merged.save(args.out, slices.origin)
    print(
        f"wrote {len(merged.xyz)} labelled points to {args.out} "
        f"(safe fraction {merged.label.mean():.3f}, {len(parts)} chunk(s))"
    )
    return 0
