"""Flat scenes in the autopilot's local frame: a top-down image, its safe/unsafe label map and the
clearance (distance to the nearest unsafe ground) at every cell.

Cell (row, col) covers north = north_max - (row + 0.5) * res, east = east_min + (col + 0.5) * res
(local NED metres around home). The ground is flat at home altitude, as SITL's is.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np


@dataclass
class SimScene:
    """Top-down BGR image, boolean safe map and the frame that places them around home."""

    name: str
    image: np.ndarray  # (H, W, 3) uint8 BGR
    safe: np.ndarray  # (H, W) bool
    res_m: float  # metres per cell
    north_max: float
    east_min: float

    def __post_init__(self) -> None:
        inside = np.pad(self.safe.astype(np.uint8), 1)  # outside the scene counts as unsafe
        self.clearance = cv2.distanceTransform(inside, cv2.DIST_L2, 5)[1:-1, 1:-1] * self.res_m

    @property
    def extent_m(self) -> tuple[float, float, float, float]:
        """(north_min, north_max, east_min, east_max)."""
        h, w = self.safe.shape
        return self.north_max - h * self.res_m, self.north_max, self.east_min, self.east_min + w * self.res_m

    def cell(self, north: float, east: float) -> tuple[int, int] | None:
        """(row, col) of a local point, None outside the scene."""
        r = int(np.floor((self.north_max - north) / self.res_m))
        c = int(np.floor((east - self.east_min) / self.res_m))
        h, w = self.safe.shape
        return (r, c) if 0 <= r < h and 0 <= c < w else None

    def lookup(self, north: float, east: float) -> tuple[bool, float]:
        """(safe, clearance_m) at a local point; outside the scene is unsafe with clearance 0."""
        rc = self.cell(north, east)
        if rc is None:
            return False, 0.0
        return bool(self.safe[rc]), float(self.clearance[rc])

    def to_pixel(self, north: np.ndarray, east: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Continuous (col, row) image coordinates of local points (pixel centres at integers)."""
        return (np.asarray(east) - self.east_min) / self.res_m - 0.5, (
            self.north_max - np.asarray(north)
        ) / self.res_m - 0.5

    def save(self, folder: Path) -> None:
        folder.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(folder / "scene.png"), self.image)
        cv2.imwrite(str(folder / "safe.png"), self.safe.astype(np.uint8) * 255)


def centred(
    name: str, image: np.ndarray, safe: np.ndarray, res_m: float, home_rc: tuple[float, float] | None = None
) -> SimScene:
    """A scene with home at cell `home_rc` (default: the centre)."""
    h, w = safe.shape
    r, c = home_rc if home_rc is not None else (h / 2.0, w / 2.0)
    return SimScene(name, image, safe, res_m, north_max=r * res_m, east_min=-c * res_m)


def textured(rng: np.random.Generator, shape: tuple[int, int], base: float, amplitude: float) -> np.ndarray:
    """Gray texture in [0, 255]: multi-scale noise around `base` (real imagery is never flat)."""
    h, w = shape
    out = np.full((h, w), base, dtype=np.float32)
    for cells, amp in ((8, 1.0), (32, 0.6), (128, 0.4)):
        knots = rng.standard_normal((cells + 1, cells + 1)).astype(np.float32)
        out += amplitude * amp * cv2.resize(knots, (w, h), interpolation=cv2.INTER_CUBIC)
    out += rng.normal(0.0, amplitude * 0.5, (h, w)).astype(np.float32)
    return np.clip(out, 0, 255)


def bright_pad_scene(
    seed: int = 0,
    *,
    size_m: float = 60.0,
    res_m: float = 0.05,
    pad_centre_ne: tuple[float, float] = (6.0, 4.0),
    pad_side_m: float = 6.0,
) -> SimScene:
    """Dark textured ground (unsafe) with one bright textured square pad (safe) away from home.

    For a model whose output is known (bright = safe): the only safe area is the pad.
    """
    rng = np.random.default_rng(seed)
    n = round(size_m / res_m)
    gray = textured(rng, (n, n), 55.0, 14.0)
    scene = centred(f"pad:{seed}", np.zeros((n, n, 3), np.uint8), np.zeros((n, n), bool), res_m)
    north, east = pad_centre_ne
    half = pad_side_m / 2.0
    c0, r0 = scene.to_pixel(np.array(north + half), np.array(east - half))
    c1, r1 = scene.to_pixel(np.array(north - half), np.array(east + half))
    r0, r1, c0, c1 = int(np.ceil(r0)), int(np.floor(r1)) + 1, int(np.ceil(c0)), int(np.floor(c1)) + 1
    gray[r0:r1, c0:c1] = textured(rng, (r1 - r0, c1 - c0), 205.0, 12.0)
    safe = np.zeros((n, n), bool)
    safe[r0:r1, c0:c1] = True
    image = cv2.cvtColor(np.clip(gray, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)
    return SimScene(scene.name, image, safe, res_m, scene.north_max, scene.east_min)


def procedural(seed: int, *, res_m: float = 0.0625, safe_level: float = 0.5) -> SimScene:
    """tools.dataset's procedural terrain for `seed`, labelled from its geometry, rendered top-down
    into an image and a label map, home at its centre."""
    from tools.dataset.features import FeatureOptions
    from tools.dataset.labels import LabelOptions
    from tools.dataset.scene import procedural_scene
    from tools.dataset.terrain import TerrainOptions

    labelled = procedural_scene(seed, TerrainOptions(), LabelOptions(), FeatureOptions())
    return top_down(
        labelled.mesh,
        labelled.mesh.bounds_xy,
        f"procedural:{seed}",
        res_m=res_m,
        safe_level=safe_level,
        texture_seed=seed,
    )


def survey(path: Path, seed: int = 0, *, res_m: float = 0.0625, chunk_m: float = 160.0) -> SimScene:
    """A real survey (e.g. an RGB photogrammetry cloud) meshed and labelled by tools.dataset (the
    paper's geometric rules), rendered top-down; the first chunk of `chunk_m` (default: all of a
    small survey). Holes in the cloud (no surface) are unsafe."""
    from tools.dataset.features import FeatureOptions
    from tools.dataset.labels import LabelOptions
    from tools.dataset.scene import SurveyOptions, SurveySlices

    slices = SurveySlices(path, SurveyOptions(chunk_m=chunk_m), LabelOptions(), FeatureOptions(), seed)
    labelled = next(iter(slices))
    return top_down(labelled.mesh, labelled.aim_bounds, f"survey:{path.name}", res_m=res_m)


def top_down(
    mesh,
    bounds: tuple[float, float, float, float],
    name: str,
    *,
    res_m: float = 0.0625,
    safe_level: float = 0.5,
    texture_seed: int = 0,
) -> SimScene:
    """Render a labelled SurfaceMesh straight down over `bounds` (x east, y north, z up) with a camera
    5 km up (near-orthographic) into a SimScene with home at the centre of `bounds`."""
    from tools.dataset.camera import Camera
    from tools.dataset.render import Lighting, Renderer

    xmin, ymin, xmax, ymax = bounds
    side = max(xmax - xmin, ymax - ymin)
    n = round(side / res_m)
    up = 5000.0 + float(mesh.vertices[:, 2].max())
    f = (n / 2.0) / (side / 2.0 / up)
    # camera axes in world: right = +x (east), down (image rows) = -y (south), forward = -z
    rotation = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
    cam = Camera(
        n,
        n,
        f,
        f,
        (n - 1) / 2.0,
        (n - 1) / 2.0,
        np.array([(xmin + xmax) / 2.0, (ymin + ymax) / 2.0, up]),
        rotation,
    )
    view = Renderer(mesh, texture_seed=texture_seed).render(cam, Lighting())
    rgb = np.clip(np.round(view.color * 255.0), 0, 255).astype(np.uint8)
    return centred(name, rgb[..., ::-1].copy(), view.mask(safe_level) > 0, res_m)


def random_pad_centre(seed: int, min_m: float = 5.0, max_m: float = 8.0) -> tuple[float, float]:
    """A seeded pad centre `min_m`..`max_m` from home in a random direction (for `--scene pad`)."""
    rng = np.random.default_rng(20_000 + seed)
    r, a = rng.uniform(min_m, max_m), rng.uniform(0.0, 2.0 * np.pi)
    return round(float(r * np.cos(a)), 2), round(float(r * np.sin(a)), 2)


def ortho(labels_path: Path, data_root: Path | None = None) -> SimScene:
    """A real orthophoto with its hand-drawn labels (`tools/realdata/labels/*.json`: safe and unsafe
    polygons, default unsafe) at the label file's ground resolution, home at the image centre. Pixels
    without imagery (black fill) are unsafe. `data_root` defaults to tools.dataset's ../shared/data/real."""
    from tools.dataset.commands.common import REAL_DATA
    from tools.dataset.ortho import LabelError, label_raster, load_labels, no_data

    try:
        labels = load_labels(labels_path, data_root or REAL_DATA)
    except LabelError as exc:
        raise ValueError(str(exc)) from None
    image = cv2.imread(str(labels.image), cv2.IMREAD_COLOR)
    if image is None:
        raise ValueError(f"scene {labels.image}: OpenCV cannot read this image")
    valid = ~no_data(image.astype(np.float32) / 255.0)
    safe = (label_raster(labels.regions, image.shape[:2]) > 0) & valid
    return centred(f"ortho:{labels.scene}", image, safe, labels.gsd_m)


def from_files(image_path: Path, safe_path: Path, res_m: float) -> SimScene:
    """A scene from a top-down image and a mask (255 safe) of the same size, home at the centre."""
    image = cv2.imread(str(image_path), cv2.IMREAD_COLOR)
    mask = cv2.imread(str(safe_path), cv2.IMREAD_GRAYSCALE)
    if image is None or mask is None:
        raise ValueError(f"scene {image_path} / {safe_path}: not readable images")
    if image.shape[:2] != mask.shape:
        raise ValueError(f"scene {image_path}: image {image.shape[:2]} and mask {mask.shape} differ in size")
    return centred(image_path.stem, image, mask > 127, res_m)
