"""`python -m tools.dataset build`: an image/mask data set rendered from surveys or the procedural terrain."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ..augment import AugmentOptions
from ..camera import CameraOptions
from .common import REAL_DATA, add_camera_args, add_scene_args, command_line, scene_plan

DESCRIPTION = None  # the --help text is the options alone


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The `build` options."""
    p.add_argument("surveys", nargs="*", type=Path, metavar="SURVEY", help="LAS/LAZ/PLY/OBJ surveys")
    p.add_argument("--out", type=Path, required=True, help="output folder (images/, masks/, index.csv)")
    p.add_argument("--count", type=int, default=100, help="number of image/mask pairs")
    p.add_argument("--seed", type=int, default=0, help="seed of everything random (same seed: same data set)")
    p.add_argument(
        "--images-per-scene",
        type=int,
        default=250,
        help="procedural terrain: a new terrain after this many images",
    )
    p.add_argument("--test-fraction", type=float, default=0.15, help="share of images in the test split")
    p.add_argument(
        "--representative-fraction",
        type=float,
        default=0.05,
        help="share of images in the representative (quantisation calibration) split",
    )
    p.add_argument("--min-height", type=float, default=5.0, help="camera height above the aimed point, m")
    p.add_argument("--max-height", type=float, default=45.0, help="camera height above the aimed point, m")
    p.add_argument("--max-deflection", type=float, default=45.0, help="largest angle from nadir, degrees")
    p.add_argument(
        "--real-textures",
        nargs="+",
        type=Path,
        default=None,
        metavar="LABELS",
        help="procedural terrain: ground materials wear detail cut from the safe ground of these "
        "train-split label files or folders (tools/realdata/labels; validation files are skipped "
        "in a folder, refused when named)",
    )
    p.add_argument(
        "--texture-root",
        type=Path,
        default=REAL_DATA,
        help="folder the --real-textures label files' image paths are relative to",
    )
    p.add_argument("--no-augment", action="store_true", help="no brightness/contrast/blur/noise augmentation")
    p.add_argument("--workers", type=int, default=2, help="render processes (the scene is shared by fork)")
    p.add_argument(
        "--camera-effects",
        action="store_true",
        help="instead of the plain photometric augmentation: random colour-to-grey weights and a real "
        "camera's effects (exposure, vignetting, haze, cloud shadows, defocus/motion blur, noise, JPEG)",
    )
    p.add_argument(
        "--colour",
        action="store_true",
        help="RGB images (random white balance and saturation, then the camera effects) for a colour "
        "model; needs --camera-effects",
    )
    p.add_argument(
        "--glints",
        type=float,
        default=0.0,
        metavar="P",
        help="share of images with sun glints (sparkles) on water, 0..1 (default 0: none)",
    )
    p.add_argument(
        "--min-hit-fraction",
        type=float,
        default=0.0,
        help="redraw a camera whose view sees less than this share of terrain (surveys: no sky)",
    )
    add_camera_args(p, 512, 512)
    add_scene_args(p)


def real_texture_bank(items: list[Path], root: Path, seed: int) -> list:
    """The texture bank of --real-textures: named files as given, folders' train-split files."""
    from ..ortho import load_labels
    from ..texture_bank import cut_textures

    images = []
    for item in items:
        if item.is_dir():
            found = [load_labels(f, root) for f in sorted(item.glob("*.json"))]
            images.extend(x for x in found if x.split == "train")
        elif item.is_file():
            images.append(load_labels(item, root))
        else:
            raise ValueError(f"--real-textures {item}: no such label file or folder")
    if not images:
        raise ValueError(f"--real-textures {' '.join(map(str, items))}: no train-split label file")
    return cut_textures(images, np.random.default_rng([seed, 55]))


def main(args: argparse.Namespace) -> int:
    """Render the data set; print how many pairs and their mean safe fraction."""
    from ..dataset import BuildOptions, build

    if args.count < 1:
        raise ValueError("--count must be at least 1")
    if not 0.0 <= args.glints <= 1.0:
        raise ValueError(f"--glints must be a share between 0 and 1, not {args.glints}")
    if args.colour and not args.camera_effects:
        raise ValueError("--colour needs --camera-effects (colour images get the real-camera effects)")
    cam = CameraOptions(
        width=args.width,
        height=args.height,
        hfov_deg=args.hfov,
        min_height_m=args.min_height,
        max_height_m=args.max_height,
        max_deflection_deg=args.max_deflection,
    )
    opts = BuildOptions(
        count=args.count,
        seed=args.seed,
        test_fraction=args.test_fraction,
        representative_fraction=args.representative_fraction,
        augment=not args.no_augment,
        safe_level=args.safe_level,
        camera=cam,
        photometric=AugmentOptions(glint_prob=args.glints),
        camera_effects=args.camera_effects,
        min_hit_fraction=args.min_hit_fraction,
        colour=args.colour,
    )
    bank = real_texture_bank(args.real_textures, args.texture_root, args.seed) if args.real_textures else None
    plan = scene_plan(args, args.count, args.images_per_scene)
    rows = build(args.out, plan, opts, command_line(), args.workers, bank)
    safe = sum(r["safe_fraction"] for r in rows) / len(rows)
    short = sum(r["hit_fraction"] < args.min_hit_fraction for r in rows)
    note = f"; {short} saw less surface than --min-hit-fraction (index.csv hit_fraction)" if short else ""
    print(f"wrote {len(rows)} image/mask pairs to {args.out} (mean safe fraction {safe:.2f}{note})")
    return 0
