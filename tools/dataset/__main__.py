"""`python -m tools.dataset {build,label,videos,sites,sample}`: synthetic landing-site data sets."""

from __future__ import annotations

import argparse
import math
import shlex
import sys
from collections.abc import Iterator
from pathlib import Path

from .augment import AugmentOptions
from .camera import CameraOptions
from .features import FeatureOptions
from .labels import LabelOptions
from .scene import LabelledScene, SurveyOptions, SurveySlices, procedural_scene
from .terrain import TerrainOptions

PROG = "python -m tools.dataset"
REAL_LABELS = Path(__file__).resolve().parent.parent / "realdata" / "labels"
REAL_DATA = Path(__file__).resolve().parent.parent.parent.parent / "shared" / "data" / "real"


def _fmt() -> type[argparse.HelpFormatter]:
    return argparse.ArgumentDefaultsHelpFormatter


def _add_scene_args(p: argparse.ArgumentParser) -> None:
    """Label rules, survey handling and procedural terrain options shared by every subcommand."""
    g = p.add_argument_group("labels (the paper's geometric rules)")
    g.add_argument("--verticality-max", type=float, default=0.01, help="unsafe above this 1-|n_z|")
    g.add_argument("--variation-max", type=float, default=0.002, help="unsafe above this surface variation")
    g.add_argument("--verticality-radius", type=float, default=0.5, help="normal/verticality radius, m")
    g.add_argument("--variation-radius", type=float, default=2.0, help="surface-variation radius, m")
    g.add_argument("--sigma", type=float, default=2.0, help="Gaussian smoothing of the label, m (0: none)")
    g.add_argument("--label-spacing", type=float, default=0.25, help="spacing of labelled surface points, m")
    g.add_argument("--safe-level", type=float, default=0.5, help="smoothed label above this is safe")
    g.add_argument(
        "--plain-smoothing",
        action="store_true",
        help="the paper's plain smoothing: may turn thin unsafe objects safe (default keeps them)",
    )
    g = p.add_argument_group("surveys")
    g.add_argument(
        "--unsafe-class",
        type=int,
        action="append",
        default=None,
        help="LAS class forced unsafe; repeat for several (default: 9, water)",
    )
    g.add_argument(
        "--polygons",
        type=Path,
        default=None,
        help='JSON file {"unsafe": [[[x, y], ...], ...]} of unsafe areas (survey coordinates)',
    )
    g.add_argument(
        "--chunk", type=float, default=80.0, help="slice large surveys into squares of this side, m"
    )
    g.add_argument(
        "--max-edge",
        type=float,
        default=None,
        help="drop Delaunay triangles with a longer edge, m (default: 5x the median edge)",
    )
    g.add_argument(
        "--mesh-cell",
        type=float,
        default=None,
        help="point clouds: keep one point per cell of this side before meshing, m "
        "(default: 1.5/sqrt(point density), at least 0.1)",
    )
    g.add_argument(
        "--mesh-height",
        choices=("median", "top"),
        default="median",
        help="which point of each cell: median (denoises ground) or top (canopy envelope)",
    )
    g.add_argument(
        "--units-per-metre",
        type=float,
        default=None,
        help="coordinate units per metre (default: from the LAS GeoKeys, else 1)",
    )
    g = p.add_argument_group("procedural terrain (used when no survey is given)")
    g.add_argument("--terrain-size", type=float, default=128.0, help="side of the procedural world, m")
    g.add_argument("--terrain-spacing", type=float, default=0.125, help="height-field grid spacing, m")


def _add_camera_args(p: argparse.ArgumentParser, width: int, height: int) -> None:
    g = p.add_argument_group("camera")
    g.add_argument("--width", type=int, default=width, help="image width, px")
    g.add_argument("--height", type=int, default=height, help="image height, px")
    g.add_argument("--hfov", type=float, default=65.0, help="horizontal field of view, degrees")


def _options(args: argparse.Namespace) -> tuple[LabelOptions, FeatureOptions, SurveyOptions, TerrainOptions]:
    labels = LabelOptions(
        verticality_max=args.verticality_max,
        variation_max=args.variation_max,
        sigma_m=args.sigma,
        label_spacing_m=args.label_spacing,
        safe_level=args.safe_level,
        keep_hard_unsafe=not args.plain_smoothing,
    )
    features = FeatureOptions(
        verticality_radius=args.verticality_radius, variation_radius=args.variation_radius
    )
    survey = SurveyOptions(
        unsafe_classes=tuple(args.unsafe_class) if args.unsafe_class is not None else (9,),
        polygons=args.polygons,
        chunk_m=args.chunk,
        max_edge_m=args.max_edge,
        units_per_metre=args.units_per_metre,
        mesh_cell_m=args.mesh_cell,
        mesh_height=args.mesh_height,
    )
    terrain = TerrainOptions(size_m=args.terrain_size, spacing_m=args.terrain_spacing)
    return labels, features, survey, terrain


def scene_plan(args: argparse.Namespace, count: int, per_scene: int) -> Iterator[tuple[LabelledScene, int]]:
    """(scene, images from it) pairs adding up to `count`: surveys' chunks share the images evenly,
    else one procedural terrain per `per_scene` images (seeds seed*1000 + k)."""
    labels, features, survey, terrain = _options(args)
    if args.surveys:
        slices = [SurveySlices(p, survey, labels, features, args.seed) for p in args.surveys]
        total = sum(len(s) for s in slices)
        if total == 0:
            raise ValueError("no survey has enough points to render")
        done = k = 0
        for s in slices:
            for scene in s:
                n = (count - done) // (total - k)
                k += 1
                done += n
                yield scene, n
        return
    n_scenes = max(1, math.ceil(count / per_scene))
    done = 0
    for k in range(n_scenes):
        n = (count - done) // (n_scenes - k)
        done += n
        yield procedural_scene(args.seed * 1000 + k, terrain, labels, features), n


def cmd_build(args: argparse.Namespace) -> int:
    from .dataset import BuildOptions, build

    if args.count < 1:
        raise ValueError("--count must be at least 1")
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
        photometric=AugmentOptions(),
        camera_effects=args.camera_effects,
        min_hit_fraction=args.min_hit_fraction,
    )
    command = f"{PROG} {shlex.join(sys.argv[1:])}"
    rows = build(args.out, scene_plan(args, args.count, args.images_per_scene), opts, command, args.workers)
    safe = sum(r["safe_fraction"] for r in rows) / len(rows)
    print(f"wrote {len(rows)} image/mask pairs to {args.out} (mean safe fraction {safe:.2f})")
    return 0


def _add_ortho_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "labels",
        nargs="*",
        type=Path,
        default=[REAL_LABELS],
        metavar="LABELS",
        help="label JSON files or folders of them",
    )
    p.add_argument(
        "--data-root",
        type=Path,
        default=REAL_DATA,
        help="folder the label files' image paths are relative to",
    )


def _label_files(args: argparse.Namespace, split: str) -> list:
    from .ortho import load_labels

    files: list[Path] = []
    for item in args.labels:
        files.extend(sorted(item.glob("*.json")) if item.is_dir() else [item])
    labels = [load_labels(f, args.data_root) for f in files]
    chosen = [lab for lab in labels if lab.split == split]
    if not chosen:
        raise ValueError(f"no label file of split '{split}' among {len(files)} given")
    return chosen


def cmd_ortho(args: argparse.Namespace) -> int:
    from .ortho_data import OrthoBuildOptions, build_ortho

    opts = OrthoBuildOptions(
        count=args.count,
        seed=args.seed,
        max_upsample=args.max_upsample,
        max_gsd_m=args.max_gsd,
        max_deflection_deg=args.max_deflection,
        test_fraction=args.test_fraction,
    )
    scenes = _label_files(args, args.split)
    rows = build_ortho(args.out, scenes, opts, f"{PROG} {shlex.join(sys.argv[1:])}")
    safe = sum(r["safe_fraction"] for r in rows) / len(rows)
    print(f"wrote {len(rows)} pairs from {len(scenes)} images to {args.out} (mean safe fraction {safe:.2f})")
    return 0


def cmd_realval(args: argparse.Namespace) -> int:
    from .ortho_data import ValidationOptions, render_validation
    from .videos import FlightOptions

    opts = ValidationOptions(
        flight=FlightOptions(seconds=args.seconds, fps=args.fps),
        max_upsample=args.max_upsample,
        seed=args.seed,
    )
    scenes = _label_files(args, "validation")
    manifest = render_validation(args.out, scenes, opts, f"{PROG} {shlex.join(sys.argv[1:])}")
    print(f"wrote {manifest} ({sum(len(s.sites) for s in scenes)} flights from {len(scenes)} images)")
    return 0


def cmd_label(args: argparse.Namespace) -> int:
    import numpy as np

    from .labels import LabelledPoints

    labels, features, survey, _ = _options(args)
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


def cmd_sites(args: argparse.Namespace) -> int:
    from .videos import pick_sites, write_sites

    labels, features, survey, terrain = _options(args)
    scene = _single_scene(args, labels, features, survey, terrain)
    sites = pick_sites(scene, args.count, args.radius, args.seed, args.safe_level)
    write_sites(args.out, sites)
    print(f"wrote {len(sites)} sites to {args.out}")
    return 0


def cmd_videos(args: argparse.Namespace) -> int:
    from .videos import FlightOptions, pick_sites, read_sites, render_videos

    labels, features, survey, terrain = _options(args)
    sites = read_sites(args.sites) if args.sites is not None else None  # a bad file fails before the scene
    scene = _single_scene(args, labels, features, survey, terrain)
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


def cmd_sample(args: argparse.Namespace) -> int:
    from .videos import FlightOptions, render_sample

    labels, features, _, terrain = _options(args)
    scene = procedural_scene(args.seed, terrain, labels, features)
    flight = FlightOptions(
        seconds=args.seconds, fps=args.fps, width=args.width, height=args.height, hfov_deg=args.hfov
    )
    command = f"{PROG} {shlex.join(sys.argv[1:])}"
    info = render_sample(scene, args.out, flight, args.altitude, args.square, command, args.seed)
    print(f"wrote {args.out} ({info['frames']} frames) and {Path(args.out).with_suffix('.json')}")
    return 0


def _single_scene(args, labels, features, survey, terrain) -> LabelledScene:
    """The first chunk of the first survey, or the procedural terrain for --seed."""
    if args.surveys:
        for scene in SurveySlices(args.surveys[0], survey, labels, features, args.seed):
            return scene
        raise ValueError(f"{args.surveys[0]}: not enough points")
    return procedural_scene(args.seed, terrain, labels, features)


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__, formatter_class=_fmt())
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser(
        "build",
        formatter_class=_fmt(),
        help="render an image/mask data set (no survey: the procedural terrain)",
    )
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
    p.add_argument("--no-augment", action="store_true", help="no brightness/contrast/blur/noise augmentation")
    p.add_argument("--workers", type=int, default=2, help="render processes (the scene is shared by fork)")
    p.add_argument(
        "--camera-effects",
        action="store_true",
        help="instead of the plain photometric augmentation: random colour-to-grey weights and a real "
        "camera's effects (exposure, vignetting, haze, cloud shadows, defocus/motion blur, noise, JPEG)",
    )
    p.add_argument(
        "--min-hit-fraction",
        type=float,
        default=0.0,
        help="redraw a camera whose view sees less than this share of terrain (surveys: no sky)",
    )
    _add_camera_args(p, 512, 512)
    _add_scene_args(p)
    p.set_defaults(func=cmd_build)

    p = sub.add_parser(
        "ortho",
        formatter_class=_fmt(),
        help="render an image/mask data set from hand-labelled real orthophotos (label JSON files)",
    )
    _add_ortho_args(p)
    p.add_argument("--out", type=Path, required=True, help="output folder (images/, masks/, index.csv)")
    p.add_argument("--count", type=int, default=1000, help="number of image/mask pairs")
    p.add_argument("--seed", type=int, default=0, help="seed of everything random")
    p.add_argument("--split", choices=("train", "validation"), default="train", help="split to use")
    p.add_argument("--max-upsample", type=float, default=2.0, help="camera px vs image px, finest")
    p.add_argument("--max-gsd", type=float, default=0.3, help="coarsest ground resolution, m/px")
    p.add_argument("--max-deflection", type=float, default=40.0, help="largest angle from nadir, degrees")
    p.add_argument("--test-fraction", type=float, default=0.1, help="share of images in the test split")
    p.set_defaults(func=cmd_ortho)

    p = sub.add_parser(
        "realval",
        formatter_class=_fmt(),
        help="render the real-imagery validation flights (one per labelled site) + manifest.csv",
    )
    _add_ortho_args(p)
    p.add_argument("--out", type=Path, required=True, help="output folder (MP4s, manifest.csv, sites.csv)")
    p.add_argument("--seed", type=int, default=0, help="seed of the flight paths")
    p.add_argument("--seconds", type=float, default=10.0, help="flight length, s")
    p.add_argument("--fps", type=float, default=10.0, help="frames per second")
    p.add_argument("--max-upsample", type=float, default=1.5, help="camera px vs image px, finest")
    p.set_defaults(func=cmd_realval)

    p = sub.add_parser("label", formatter_class=_fmt(), help="write labelled survey points (npz)")
    p.add_argument("survey", type=Path, metavar="SURVEY", help="LAS/LAZ/PLY/OBJ survey")
    p.add_argument(
        "--out",
        type=Path,
        required=True,
        help="POINTS.npz with xyz, verticality, surface_variation, override, label (1 = safe)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the surface resampling")
    _add_scene_args(p)
    p.set_defaults(func=cmd_label)

    for name, helptext in (
        ("sites", "pick N safe and N unsafe validation sites"),
        ("videos", "render validation flights holding a site at the image centre"),
    ):
        p = sub.add_parser(name, formatter_class=_fmt(), help=helptext)
        p.add_argument(
            "surveys",
            nargs="*",
            type=Path,
            metavar="SURVEY",
            help="survey (its first chunk); none: the procedural terrain for --seed",
        )
        p.add_argument(
            "--out",
            type=Path,
            required=True,
            help="sites CSV" if name == "sites" else "folder for the MP4s and manifest.csv",
        )
        p.add_argument("--count", type=int, default=5, help="number of safe and of unsafe sites (each)")
        p.add_argument(
            "--radius", type=float, default=1.5, help="site radius, m (the label must hold over it)"
        )
        p.add_argument("--seed", type=int, default=0, help="seed of the terrain, sites and flights")
        if name == "videos":
            p.add_argument("--sites", type=Path, default=None, help="sites CSV from `sites` (default: pick)")
            p.add_argument("--seconds", type=float, default=10.0, help="flight length, s")
            p.add_argument("--fps", type=float, default=10.0, help="frames per second")
            p.add_argument("--min-distance", type=float, default=5.0, help="camera-to-site distance, m")
            p.add_argument("--max-distance", type=float, default=20.0, help="camera-to-site distance, m")
            p.add_argument("--min-tilt", type=float, default=45.0, help="camera tilt below horizon, degrees")
            p.add_argument("--max-tilt", type=float, default=90.0, help="camera tilt below horizon, degrees")
            _add_camera_args(p, 640, 480)
        _add_scene_args(p)
        p.set_defaults(func=cmd_sites if name == "sites" else cmd_videos)

    p = sub.add_parser(
        "sample",
        formatter_class=_fmt(),
        help="render the bundled sample flight (payload/data/sample.mp4 + .json)",
    )
    p.add_argument("--out", type=Path, default=Path("payload/data/sample.mp4"), help="MP4 path")
    p.add_argument("--seed", type=int, default=7, help="procedural terrain seed")
    p.add_argument("--seconds", type=float, default=10.0, help="flight length, s")
    p.add_argument("--fps", type=float, default=10.0, help="frames per second")
    p.add_argument("--altitude", type=float, default=18.0, help="flight height above the terrain, m")
    p.add_argument("--square", type=int, default=96, help="side of the central square for the truth, px")
    _add_camera_args(p, 640, 480)
    _add_scene_args(p)
    p.set_defaults(func=cmd_sample)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = make_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, OSError) as exc:
        print(f"{PROG} {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
