"""Real imagery as a scene: an orthophoto (or a near-nadir photo) with a hand-labelled polygon mask,
draped on a flat ground plane and seen by the same pinhole cameras as the rendered scenes.

A plane seen by a pinhole camera is a homography, so a view is one `cv2.warpPerspective` of the
image and of its label (pixel-aligned by construction), from the pyramid level whose ground
resolution matches the camera's, so far views are not aliased. World frame: x east along the image
columns, y north (against the rows), z up, metres; image pixel (c, r) sits at (c * gsd, -r * gsd, 0).

Label files (JSON, one per image, in `tools/realdata/labels/`) are data: polygons in the image's pixel
coordinates with a class and a one-line reason; everything outside a safe polygon is unsafe
(uncertain = unsafe), unsafe polygons are painted over safe ones, and no-data pixels are unsafe.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from .camera import Camera
from .render import View

CLASSES = ("safe", "unsafe")
SPLITS = ("train", "validation")


class LabelError(ValueError):
    """A label file is missing, malformed or names an image that is not there."""


@dataclass(frozen=True)
class Region:
    """One hand-drawn polygon (image pixel coordinates) with its class and the reason for it."""

    cls: str
    reason: str
    polygon: np.ndarray  # (N, 2) float, x right, y down


@dataclass(frozen=True)
class LabelledSite:
    """A validation site picked by the labeller: image pixel position, truth and the hard case it is."""

    name: str
    x: float
    y: float
    truth: str
    case: str
    why: str


@dataclass(frozen=True)
class OrthoLabels:
    """The contents of one label file."""

    path: Path
    scene: str
    image: Path
    gsd_m: float
    gsd_how: str
    split: str
    regions: tuple[Region, ...]
    sites: tuple[LabelledSite, ...] = field(default=())


def load_labels(path: Path, data_root: Path) -> OrthoLabels:
    """Parse and check one label file; `data_root` is the folder the file's `image` is relative to."""
    path = Path(path)
    try:
        raw = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise LabelError(f"label file {path}: {exc}") from None

    def need(key: str, kind: type) -> object:
        if not isinstance(raw.get(key), kind):
            raise LabelError(f"label file {path}: '{key}' missing or not a {kind.__name__}")
        return raw[key]

    gsd = float(need("gsd_m", (int, float)))  # type: ignore[arg-type]
    if not 0.001 <= gsd <= 5.0:
        raise LabelError(f"label file {path}: gsd_m {gsd} is not a plausible ground resolution (m/px)")
    split = str(need("split", str))
    if split not in SPLITS:
        raise LabelError(f"label file {path}: split '{split}' is not one of {', '.join(SPLITS)}")
    if raw.get("default", "unsafe") != "unsafe":
        raise LabelError(f"label file {path}: default must be 'unsafe' (uncertain = unsafe)")
    regions = []
    for k, reg in enumerate(need("regions", list)):  # type: ignore[arg-type]
        cls = reg.get("class")
        pts = np.asarray(reg.get("polygon", []), dtype=float)
        if cls not in CLASSES or pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 3:
            raise LabelError(
                f"label file {path}: region {k} needs a class safe|unsafe and >= 3 [x, y] points"
            )
        regions.append(Region(cls, str(reg.get("reason", "")), pts))
    sites = []
    for k, s in enumerate(raw.get("sites", []) or []):
        if s.get("truth") not in CLASSES:
            raise LabelError(f"label file {path}: site {k} truth must be safe|unsafe")
        sites.append(
            LabelledSite(
                str(s.get("name", f"site{k}")),
                float(s["x"]),
                float(s["y"]),
                s["truth"],
                str(s.get("case", "")),
                str(s.get("why", "")),
            )
        )
    image = Path(data_root) / str(need("image", str))
    if not image.is_file():
        raise LabelError(f"label file {path}: image {image} not found")
    return OrthoLabels(
        path,
        str(need("scene", str)),
        image,
        gsd,
        str(raw.get("gsd_how", "")),
        split,
        tuple(regions),
        tuple(sites),
    )


def label_raster(regions: tuple[Region, ...], shape: tuple[int, int]) -> np.ndarray:
    """uint8 mask (255 safe, 0 unsafe): unsafe everywhere, safe polygons, then unsafe polygons on top."""
    mask = np.zeros(shape, dtype=np.uint8)
    for cls, value in (("safe", 255), ("unsafe", 0)):
        _paint(mask, [r for r in regions if r.cls == cls], value)
    return mask


def _paint(mask: np.ndarray, regions: list[Region], value: int) -> None:
    """Fill each of `regions`' polygons into `mask` with `value` (1/16-pixel vertex precision).

    One `fillPoly` call per polygon: given several contours at once, OpenCV fills by parity, so
    where two polygons overlap (a tree and its shadow, two bushes) it would leave a hole, and an
    overlap of two unsafe polygons painted over a safe one would come out safe."""
    for r in regions:
        cv2.fillPoly(mask, [np.round(r.polygon * 16).astype(np.int32)], value, lineType=cv2.LINE_8, shift=4)


def names_any(region: Region, words: tuple[str, ...]) -> bool:
    """Whether `region` is unsafe and its reason names one of `words` (case-insensitive)."""
    reason = region.reason.lower()
    return region.cls == "unsafe" and any(w.lower() in reason for w in words)


def matching_regions(
    regions: tuple[Region, ...], shape: tuple[int, int], words: tuple[str, ...]
) -> np.ndarray:
    """bool mask of the unsafe polygons whose reason names any of `words` (case-insensitive): the
    hazards a data set is told to aim at (`--aim-at roof,house`)."""
    mask = np.zeros(shape, dtype=np.uint8)
    _paint(mask, [r for r in regions if names_any(r, words)], 1)
    return mask > 0


def read_rgb(path: Path) -> np.ndarray:
    """An image file as float32 RGB in [0, 1]."""
    level = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)  # GeoTIFF tags are not OpenCV's
    try:
        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    finally:
        cv2.utils.logging.setLogLevel(level)
    if bgr is None:
        raise LabelError(f"{path}: OpenCV cannot read this image")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB).astype(np.float32) / 255.0


def no_data(rgb: np.ndarray) -> np.ndarray:
    """Pixels that carry no imagery: pure black (the usual fill of orthomosaics' corners)."""
    return rgb.max(axis=2) <= 1.0 / 255.0


class OrthoScene:
    """A labelled orthophoto on the ground plane: the `Renderer` interface (`surface_at`, `render`) and
    the `LabelledScene` fields (`source`, `aim_bounds`) that cameras and flights need."""

    def __init__(self, labels: OrthoLabels, aim_margin_m: float = 2.0, mirror: bool = True) -> None:
        self.labels = labels
        self.mirror = mirror  # beyond the image's edges, views see its mirror image (and mirrored label)
        self.source = f"ortho:{labels.scene}"
        rgb = read_rgb(labels.image)
        valid = ~no_data(rgb)
        safe = (label_raster(labels.regions, rgb.shape[:2]) > 0) & valid
        self.gsd = labels.gsd_m
        self.shape = rgb.shape[:2]
        # Pyramid: level k has ground resolution gsd * 2^k. Label and validity as float coverage.
        self._levels = [(rgb, safe.astype(np.float32), valid.astype(np.float32))]
        while min(self._levels[-1][0].shape[:2]) > 64:
            self._levels.append(tuple(cv2.pyrDown(a) for a in self._levels[-1]))  # type: ignore[arg-type]
        self._ones = [np.ones(lv[0].shape[:2], dtype=np.float32) for lv in self._levels]  # image rectangles
        h, w = self.shape
        m = aim_margin_m
        self.aim_bounds = (m, -(h - 1) * self.gsd + m, (w - 1) * self.gsd - m, -m)
        self.safe = safe
        self.valid = valid
        self.unsafe = valid & ~safe  # seen ground that is not safe (the unsafe aims' pool)
        self._drawn_levels: list[np.ndarray] | None = None  # built by the first `drawn_view`

    def world_to_pixel(self, xy: np.ndarray) -> np.ndarray:
        """Image (column, row) of world points (N, 2)."""
        xy = np.asarray(xy, dtype=float)
        return np.stack([xy[:, 0] / self.gsd, -xy[:, 1] / self.gsd], axis=1)

    def pixel_to_world(self, cr: np.ndarray) -> np.ndarray:
        """World (x, y) of image (column, row) positions (N, 2)."""
        cr = np.asarray(cr, dtype=float)
        return np.stack([cr[:, 0] * self.gsd, -cr[:, 1] * self.gsd], axis=1)

    def surface_at(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Ground height (0, NaN outside the imagery) and label level (1 safe, 0 unsafe) at world points."""
        cr = np.round(self.world_to_pixel(xy)).astype(np.int64)
        h, w = self.shape
        inside = (cr[:, 0] >= 0) & (cr[:, 0] < w) & (cr[:, 1] >= 0) & (cr[:, 1] < h)
        c, r = np.clip(cr[:, 0], 0, w - 1), np.clip(cr[:, 1], 0, h - 1)
        ok = inside & self.valid[r, c]
        z = np.where(ok, 0.0, np.nan)
        return z, np.where(ok, self.safe[r, c].astype(float), 0.0)

    def homography(self, camera: Camera, level: int = 0) -> np.ndarray:
        """3x3 map from level-`level` image pixels to camera pixels (ground plane z = 0)."""
        s = self.gsd * 2**level
        # Pyramid pixel (c, r) is at full-resolution ((c + 0.5) * 2^k - 0.5, ...): pyrDown's centring.
        off = 0.5 * (2**level - 1) * self.gsd
        to_world = np.array([[s, 0.0, off], [0.0, -s, -off], [0.0, 0.0, 1.0]])
        k = np.array([[camera.fx, 0.0, camera.cx], [0.0, camera.fy, camera.cy], [0.0, 0.0, 1.0]])
        rt = camera.rotation.T
        plane = np.column_stack([rt[:, 0], rt[:, 1], -rt @ camera.position])
        return k @ plane @ to_world

    def _inside(self, hmat: np.ndarray, width: int, height: int, level: int) -> np.ndarray:
        """Camera pixels whose ground point lies inside the image rectangle (not mirrored)."""
        return (
            cv2.warpPerspective(
                self._ones[level], hmat, (width, height), flags=cv2.INTER_NEAREST, borderValue=0
            )
            > 0.5
        )

    def ground_resolution(self, camera: Camera) -> float:
        """Metres of ground per camera pixel at the image centre."""
        centre = camera.rotation[:, 2]
        if centre[2] >= 0:
            return np.inf
        t = camera.position[2] / -centre[2]
        return float(t / camera.fx / abs(centre[2]) ** 0.5)

    def _level(self, camera: Camera) -> int:
        """The pyramid level whose resolution the camera's centre pixel needs."""
        level = int(np.clip(np.floor(np.log2(max(self.ground_resolution(camera) / self.gsd, 1.0))), 0, 10))
        return min(level, len(self._levels) - 1)

    def drawn_view(self, camera: Camera) -> np.ndarray:
        """bool per camera pixel: its ground lies inside a drawn polygon (safe or unsafe), so its label
        was decided by the labeller and not by the file's default ("unsafe" where nothing was drawn).
        Warped as `render` warps the label (same level, interpolation and mirrored border)."""
        if self._drawn_levels is None:
            drawn = np.zeros(self.shape, dtype=np.uint8)
            _paint(drawn, list(self.labels.regions), 1)
            self._drawn_levels = [drawn.astype(np.float32)]
            while len(self._drawn_levels) < len(self._levels):
                self._drawn_levels.append(cv2.pyrDown(self._drawn_levels[-1]))
        level = self._level(camera)
        return self._warp(self._drawn_levels[level], self.homography(camera, level), camera) > 0.5

    def _warp(self, a: np.ndarray, hmat: np.ndarray, camera: Camera) -> np.ndarray:
        """One pyramid-level raster seen by the camera (bilinear; mirrored beyond the image's edges
        unless `mirror` is off, then 0)."""
        border = cv2.BORDER_REFLECT_101 if self.mirror else cv2.BORDER_CONSTANT
        size = (camera.width, camera.height)
        return cv2.warpPerspective(a, hmat, size, flags=cv2.INTER_LINEAR, borderMode=border, borderValue=0)

    def render(self, camera: Camera, light: object = None) -> View:
        """The camera's view of the draped image: RGB, label level, hit (imagery seen), depth."""
        level = self._level(camera)
        rgb, safe, valid = self._levels[level]
        hmat = self.homography(camera, level)
        color, safety, seen = (self._warp(a, hmat, camera) for a in (rgb, safe, valid))
        rays = camera.pixel_rays().reshape(camera.height, camera.width, 3)
        down = rays[..., 2] < -1e-6  # rays that meet the ground in front of the camera
        hit = down & (seen > 0.5)
        depth = np.where(down, camera.position[2] / np.maximum(-rays[..., 2], 1e-6), np.inf)
        self.last_mirrored = float(
            (down & ~self._inside(hmat, camera.width, camera.height, level)).mean()
        )  # share of the last view beyond the image's edges (mirrored)
        return View(
            color=np.where(hit[..., None], color, 0.0).astype(np.float32),
            safety=np.where(hit, safety, 0.0).astype(np.float32),
            hit=hit,
            depth=depth.astype(np.float32),
        )
