"""What several `python -m tools.dataset` verbs share: their option groups and the scenes they render."""

from __future__ import annotations

import argparse
import math
import shlex
import sys
from collections.abc import Iterator
from pathlib import Path

from ..features import FeatureOptions
from ..geotiff import read_georef
from ..labels import LabelOptions
from ..scene import LabelledScene, SurveyOptions, SurveySlices, procedural_scene
from ..terrain import TerrainOptions

PROG = "python -m tools.dataset"
HELP_FORMAT = argparse.ArgumentDefaultsHelpFormatter  # every option's --help line shows its default
REAL_LABELS = Path(__file__).resolve().parents[2] / "realdata" / "labels"
REAL_DATA = Path(__file__).resolve().parents[4] / "shared" / "data" / "real"


def command_line() -> str:
    """The command line of this process, as recorded in what a verb writes (so it can be run again)."""
    return f"{PROG} {shlex.join(sys.argv[1:])}"


def add_scene_args(p: argparse.ArgumentParser) -> None:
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
        "--colour-from",
        type=Path,
        default=None,
        metavar="ORTHO.tif",
        help="colour the survey's points from this north-up GeoTIFF orthophoto (same coordinate "
        "system) and keep only the part it covers: real appearance for a survey without RGB",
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
    g.add_argument(
        "--rivers",
        type=int,
        default=0,
        help="wide rivers (flat water, labelled unsafe) across each procedural world",
    )
    g.add_argument(
        "--dry",
        type=float,
        default=0.0,
        help="chance, 0..1, that a procedural world's grass and dirt are dry or bare, with vehicle tracks",
    )
    g.add_argument(
        "--trails",
        type=float,
        default=0.0,
        help="chance, 0..1, that a procedural world's open ground is crossed by a web of trails "
        "(thin pale or dark paths: a look, labelled as the flat ground they are on)",
    )
    g.add_argument(
        "--yards",
        type=int,
        default=0,
        help="concrete yards (flat slabs with joints and stains, parked vehicles) per procedural world",
    )
    g.add_argument(
        "--houses",
        type=int,
        default=0,
        help="houses per procedural world (gable, hip or flat roofs in real roofing looks, labelled unsafe)",
    )


def add_camera_args(p: argparse.ArgumentParser, width: int, height: int) -> None:
    """The camera's image size (defaults `width` x `height`) and field of view."""
    g = p.add_argument_group("camera")
    g.add_argument("--width", type=int, default=width, help="image width, px")
    g.add_argument("--height", type=int, default=height, help="image height, px")
    g.add_argument("--hfov", type=float, default=65.0, help="horizontal field of view, degrees")


def add_flight_args(p: argparse.ArgumentParser) -> None:
    """The length and frame rate of a rendered validation flight."""
    p.add_argument("--seconds", type=float, default=10.0, help="flight length, s")
    p.add_argument("--fps", type=float, default=10.0, help="frames per second")


def add_site_args(p: argparse.ArgumentParser, out_help: str) -> None:
    """The scene and site options of `sites` and `videos` (which must pick the same sites)."""
    p.add_argument(
        "surveys",
        nargs="*",
        type=Path,
        metavar="SURVEY",
        help="survey (its first chunk); none: the procedural terrain for --seed",
    )
    p.add_argument("--out", type=Path, required=True, help=out_help)
    p.add_argument("--count", type=int, default=5, help="number of safe and of unsafe sites (each)")
    p.add_argument("--radius", type=float, default=1.5, help="site radius, m (the label must hold over it)")
    p.add_argument("--seed", type=int, default=0, help="seed of the terrain, sites and flights")


def add_ortho_args(p: argparse.ArgumentParser) -> None:
    """The label files of the real orthophotos and the folder their image paths are relative to."""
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


def options(args: argparse.Namespace) -> tuple[LabelOptions, FeatureOptions, SurveyOptions, TerrainOptions]:
    """The option records of `add_scene_args`' flags."""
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
        colour_from=args.colour_from,
    )
    if args.colour_from is not None:
        read_georef(args.colour_from)  # a missing or unreferenced photo fails before anything is written
    if args.rivers < 0:
        raise ValueError(f"--rivers must be 0 or more, not {args.rivers}")
    if not 0.0 <= args.dry <= 1.0:
        raise ValueError(f"--dry must be a chance between 0 and 1, not {args.dry}")
    if not 0.0 <= args.trails <= 1.0:
        raise ValueError(f"--trails must be a chance between 0 and 1, not {args.trails}")
    if args.yards < 0:
        raise ValueError(f"--yards must be 0 or more, not {args.yards}")
    if args.houses < 0:
        raise ValueError(f"--houses must be 0 or more, not {args.houses}")
    terrain = TerrainOptions(
        size_m=args.terrain_size,
        spacing_m=args.terrain_spacing,
        rivers=args.rivers,
        dry=args.dry,
        trails=args.trails,
        yards=args.yards,
        houses=args.houses,
    )
    return labels, features, survey, terrain


def scene_plan(args: argparse.Namespace, count: int, per_scene: int) -> Iterator[tuple[LabelledScene, int]]:
    """(scene, images from it) pairs adding up to `count`: surveys' chunks share the images evenly,
    else one procedural terrain per `per_scene` images (seeds seed*1000 + k). The options are checked
    now (a bad one raises before anything is written), the scenes made as they are iterated."""
    return _plan(args, count, per_scene, options(args))


def _plan(
    args: argparse.Namespace,
    count: int,
    per_scene: int,
    opts: tuple[LabelOptions, FeatureOptions, SurveyOptions, TerrainOptions],
) -> Iterator[tuple[LabelledScene, int]]:
    labels, features, survey, terrain = opts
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


def single_scene(args: argparse.Namespace) -> LabelledScene:
    """The first chunk of the first survey, or the procedural terrain for --seed."""
    labels, features, survey, terrain = options(args)
    if args.surveys:
        for scene in SurveySlices(args.surveys[0], survey, labels, features, args.seed):
            return scene
        raise ValueError(f"{args.surveys[0]}: not enough points")
    return procedural_scene(args.seed, terrain, labels, features)


def label_files(args: argparse.Namespace, split: str) -> list:
    """The labelled orthophotos of `split` among the given label files and folders."""
    from ..ortho import load_labels

    files: list[Path] = []
    for item in args.labels:
        files.extend(sorted(item.glob("*.json")) if item.is_dir() else [item])
    labels = [load_labels(f, args.data_root) for f in files]
    chosen = [lab for lab in labels if lab.split == split]
    if not chosen:
        raise ValueError(f"no label file of split '{split}' among {len(files)} given")
    return chosen
