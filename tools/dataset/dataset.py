"""Build an image/mask data set: random cameras over labelled scenes, augmented gray images, binary
masks, an index with camera pose/intrinsics/seed/source and split, and a contact sheet."""

from __future__ import annotations

import csv
import json
import multiprocessing as mp
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np

from .augment import (
    AugmentOptions,
    CameraEffects,
    camera_image,
    photometric,
    sample_lighting,
    to_png,
)
from .camera import Camera, CameraOptions, camera_from_target
from .progress import progress
from .render import Renderer
from .scene import LabelledScene
from .terrain import MATERIAL_IDS
from .texture_bank import GroundTexture, choose_for_materials

SPLITS = ("train", "test", "representative")
VIEW_TRIES = 20  # camera draws per image before the one that saw most surface is kept


@dataclass(frozen=True)
class BuildOptions:
    """What a build writes."""

    count: int = 100  # image/mask pairs
    seed: int = 0
    test_fraction: float = 0.15
    representative_fraction: float = 0.05  # calibration images for int8 quantisation
    augment: bool = True
    safe_level: float = 0.5
    contact_columns: int = 8
    camera: CameraOptions = field(default_factory=CameraOptions)
    photometric: AugmentOptions = field(default_factory=AugmentOptions)
    camera_effects: bool = False  # random grey weights + real-camera effects instead of `photometric`
    min_hit_fraction: float = 0.0  # redraw cameras whose view sees less terrain than this
    effects: CameraEffects = field(default_factory=CameraEffects)
    colour: bool = False  # RGB images (random white balance and saturation; needs camera_effects)


def assign_splits(count: int, seed: int, test: float, representative: float) -> list[str]:
    """Exact split sizes (rounded), shuffled by `seed`; representative images are drawn first."""
    n_rep = round(count * representative)
    n_test = round(count * test)
    if n_rep + n_test > count:
        raise ValueError("test and representative fractions add up to more than the whole data set")
    labels = ["representative"] * n_rep + ["test"] * n_test + ["train"] * (count - n_rep - n_test)
    order = np.random.default_rng([seed, 1]).permutation(count)
    return [labels[i] for i in order]


def sample_camera(
    renderer: Renderer, scene: LabelledScene, rng: np.random.Generator, opts: CameraOptions
) -> tuple[Camera, dict]:
    """A random camera aimed at a terrain point inside the scene's aim bounds (retries on misses)."""
    xmin, ymin, xmax, ymax = scene.aim_bounds
    for _ in range(100):
        xy = np.array([[rng.uniform(xmin, xmax), rng.uniform(ymin, ymax)]])
        z, _ = renderer.surface_at(xy)
        if not np.isfinite(z[0]):
            continue
        target = np.array([xy[0, 0], xy[0, 1], z[0]])
        height = rng.uniform(opts.min_height_m, opts.max_height_m)
        deflection = rng.uniform(0.0, np.radians(opts.max_deflection_deg))
        azimuth, roll = rng.uniform(0.0, 2 * np.pi, 2)
        cam = camera_from_target(target, height, deflection, azimuth, roll, opts)
        below, _ = renderer.surface_at(cam.position[None, :2])
        if np.isfinite(below[0]) and below[0] > cam.position[2] - 1.0:
            continue  # inside a tree or hill: draw again
        meta = {
            "target_x": target[0],
            "target_y": target[1],
            "target_z": target[2],
            "height_m": height,
            "deflection_deg": float(np.degrees(deflection)),
            "azimuth_deg": float(np.degrees(azimuth)),
            "roll_deg": float(np.degrees(roll)),
        }
        return cam, meta
    raise ValueError(f"{scene.source}: could not place a camera over the terrain (no surface in aim area)")


def render_pair(
    renderer: Renderer, scene: LabelledScene, rng: np.random.Generator, opts: BuildOptions
) -> tuple[np.ndarray, np.ndarray, dict]:
    """One 8-bit gray image, its 0/255 mask and the index fields (without id/split/paths)."""
    best = None
    for _ in range(VIEW_TRIES):
        cam, meta = sample_camera(renderer, scene, rng, opts.camera)
        light = sample_lighting(rng, opts.photometric)
        view = renderer.render(cam, light)
        if best is None or view.hit.mean() > best[2].hit.mean():
            best = (cam, meta, view, light)
        if view.hit.mean() >= opts.min_hit_fraction:
            break
    else:  # no draw saw enough surface: keep the one that saw most (its hit_fraction says so)
        cam, meta, view, light = best
    if opts.augment and opts.camera_effects:
        gray = camera_image(view.color, rng, opts.effects, colour=opts.colour)
    else:
        gray = view.gray()
        if opts.augment:
            gray = photometric(gray, rng, opts.photometric)
    mask = view.mask(opts.safe_level)
    origin = scene.mesh.origin
    record = {
        "source": scene.source,
        **cam.as_record(),
        **meta,
        "origin_x": float(origin[0]),
        "origin_y": float(origin[1]),
        "origin_z": float(origin[2]),
        "sun_elevation_deg": light.sun_elevation_deg,
        "sun_azimuth_deg": light.sun_azimuth_deg,
        "shadows": int(light.shadows),
        "glints": light.glints,
        "safe_fraction": float((mask > 0).mean()),
        "hit_fraction": float(view.hit.mean()),
    }
    return to_png(gray), mask, record


_JOB: tuple[Renderer, LabelledScene, BuildOptions, Path] | None = None  # the scene being rendered


def _render_one(index: int) -> dict:
    """Render and write pair `index` of the current job; returns its index record."""
    assert _JOB is not None
    renderer, scene, opts, out = _JOB
    image, mask, record = render_pair(renderer, scene, np.random.default_rng([opts.seed, index, 2]), opts)
    name = f"{index:06d}.png"
    cv2.imwrite(str(out / "images" / name), image)
    cv2.imwrite(str(out / "masks" / name), mask)
    return record


def build(
    out: Path,
    scenes: Iterable[tuple[LabelledScene, int]],
    opts: BuildOptions,
    command: str = "",
    workers: int = 1,
    ground_bank: list[GroundTexture] | None = None,
) -> list[dict]:
    """Render `opts.count` pairs over `scenes` ((scene, number of images) pairs) into `out`.

    Each image has its own generator seeded by (seed, index), so the data set does not depend on
    timing, batching or the number of worker processes: the same seed gives identical files.
    """
    out = Path(out)
    (out / "images").mkdir(parents=True, exist_ok=True)
    (out / "masks").mkdir(parents=True, exist_ok=True)
    splits = assign_splits(opts.count, opts.seed, opts.test_fraction, opts.representative_fraction)
    rows: list[dict] = []
    sheet: list[tuple[np.ndarray, np.ndarray]] = []
    index = 0
    for scene, n in scenes:
        global _JOB
        ground = choose_for_materials(ground_bank, (opts.seed, index), MATERIAL_IDS) if ground_bank else None
        _JOB = (Renderer(scene.mesh, texture_seed=opts.seed, ground=ground), scene, opts, out)
        ids = range(index, index + n)
        if workers > 1 and n > 1:
            # Forked workers share the built scene copy-on-write; results are per-index seeded.
            with mp.get_context("fork").Pool(workers) as pool:
                results = list(
                    progress(pool.imap(_render_one, ids, chunksize=2), f"render {scene.source}", n)
                )
        else:
            results = [_render_one(i) for i in progress(ids, f"render {scene.source}", n)]
        _JOB = None
        for i, record in zip(ids, results, strict=True):
            name = f"{i:06d}.png"
            row = {"id": i, "split": splits[i], "image": f"images/{name}", "mask": f"masks/{name}"}
            row.update(record)
            row["seed"] = opts.seed
            rows.append(row)
            if len(sheet) < opts.contact_columns:
                image = cv2.imread(str(out / row["image"]), cv2.IMREAD_UNCHANGED)
                sheet.append((image, cv2.imread(str(out / row["mask"]), cv2.IMREAD_GRAYSCALE)))
        index += n
    _write_index(out, rows)
    _write_meta(out, rows, opts, command, [t.source for t in ground_bank or []])
    if sheet:
        cv2.imwrite(str(out / "contact_sheet.png"), contact_sheet(sheet))
    return rows


def _write_index(out: Path, rows: list[dict]) -> None:
    with open(out / "index.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        for row in rows:
            writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})


def _write_meta(out: Path, rows: list[dict], opts: BuildOptions, command: str, textures: list[str]) -> None:
    counts = {s: sum(r["split"] == s for r in rows) for s in SPLITS}
    meta = {
        "count": len(rows),
        "splits": counts,
        "sources": sorted({r["source"] for r in rows}),
        "mask_values": {"safe": 255, "unsafe": 0},
        "image": "8-bit RGB PNG" if opts.colour else "8-bit gray PNG",
        "channels": 3 if opts.colour else 1,
        "below_min_hit_fraction": sum(r["hit_fraction"] < opts.min_hit_fraction for r in rows),
        "options": asdict(opts),
        "real_textures": textures,
        "command": command,
    }
    (out / "dataset.json").write_text(json.dumps(meta, indent=2, default=str) + "\n")


def contact_sheet(pairs: list[tuple[np.ndarray, np.ndarray]], tile: int = 192) -> np.ndarray:
    """Images on the top row, their masks below (as in the paper's example figure)."""
    colour = any(im.ndim == 3 for im, _ in pairs)

    def shown(a: np.ndarray) -> np.ndarray:
        return cv2.cvtColor(a, cv2.COLOR_GRAY2BGR) if colour and a.ndim == 2 else a

    top = [shown(cv2.resize(im, (tile, tile), interpolation=cv2.INTER_AREA)) for im, _ in pairs]
    bottom = [shown(cv2.resize(m, (tile, tile), interpolation=cv2.INTER_NEAREST)) for _, m in pairs]
    gap = shown(np.full((tile, 4), 128, dtype=np.uint8))

    def row(tiles: list[np.ndarray]) -> np.ndarray:
        return np.concatenate([x for t in tiles for x in (t, gap)][:-1], axis=1)

    between = shown(np.full((4, row(top).shape[1]), 128, np.uint8))
    return np.concatenate([row(top), between, row(bottom)], axis=0)
