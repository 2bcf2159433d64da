"""Survey points coloured from an orthophoto: where a GeoTIFF's pixels lie in map coordinates, and
the colour under each survey point where the two overlap.

Many airborne LiDAR surveys carry no colour, while an orthophoto of the same ground often exists
(issue 9: "a survey coloured from an orthophoto where they overlap"). The survey then gives the
geometry, hence the paper's labels, and the photo the real appearance. Only the north-up
georeference that orthophoto writers produce is read (GeoTIFF ModelTiepoint + ModelPixelScale);
a rotated one (ModelTransformation alone) is refused rather than guessed. The photo must be in the
survey's coordinate system; nothing is reprojected.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .sampling import bilinear
from .survey import PointCloud, geotiff_metres_per_unit

MODEL_PIXEL_SCALE = 33550
MODEL_TIEPOINT = 33922
MODEL_TRANSFORMATION = 34264
GEO_KEY_DIRECTORY = 34735
GDAL_NODATA = 42113
RASTER_TYPE_KEY = 1025  # GTRasterTypeGeoKey: 1 = PixelIsArea (the default), 2 = PixelIsPoint
LINEAR_UNITS_KEY = 3076  # ProjLinearUnitsGeoKey
MIN_OVERLAP_POINTS = 100


@dataclass(frozen=True)
class Georef:
    """A north-up raster's placement: map x of its left edge, map y of its top edge, map units per
    pixel along x and (southwards) along y, and metres per map unit."""

    x0: float
    y0: float
    sx: float
    sy: float
    metres_per_unit: float = 1.0

    def to_pixel(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Map coordinates in metres -> continuous (column, row), pixel centres at integers."""
        u = self.metres_per_unit
        col = (np.asarray(x, dtype=np.float64) / u - self.x0) / self.sx - 0.5
        row = (self.y0 - np.asarray(y, dtype=np.float64) / u) / self.sy - 0.5
        return col, row

    def bounds_m(self, width: int, height: int) -> tuple[float, float, float, float]:
        """(x min, y min, x max, y max) of a width x height raster, metres."""
        u = self.metres_per_unit
        return (
            self.x0 * u,
            (self.y0 - height * self.sy) * u,
            (self.x0 + width * self.sx) * u,
            self.y0 * u,
        )


def _geo_keys(tags: dict) -> dict[int, int]:
    """The GeoKey directory's short-valued keys (id -> value)."""
    raw = tuple(int(v) for v in tags.get(GEO_KEY_DIRECTORY, ()))
    keys = {}
    for k in range(4, len(raw) - 3, 4):
        key_id, location, count, value = raw[k : k + 4]
        if location == 0 and count == 1:
            keys[key_id] = value
    return keys


def read_georef(path: Path) -> Georef:
    """The georeference of a GeoTIFF; ValueError naming the file and what is missing."""
    from PIL import Image, UnidentifiedImageError

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such orthophoto")
    try:
        with Image.open(path) as im:
            tags = dict(getattr(im, "tag_v2", {}) or {})
    except (OSError, UnidentifiedImageError) as exc:
        raise ValueError(f"{path}: not a readable TIFF ({exc})") from None
    scale, tie = tags.get(MODEL_PIXEL_SCALE), tags.get(MODEL_TIEPOINT)
    if scale is None or tie is None or len(scale) < 2 or len(tie) < 6:
        rotated = ""
        if MODEL_TRANSFORMATION in tags:
            rotated = " (it has a rotated ModelTransformation, not supported)"
        raise ValueError(
            f"{path}: no GeoTIFF georeference (ModelTiepoint + ModelPixelScale){rotated}; "
            "export the orthophoto north-up as a GeoTIFF in the survey's coordinate system"
        )
    sx, sy = float(scale[0]), float(scale[1])
    if not (sx > 0 and sy > 0 and np.isfinite(sx) and np.isfinite(sy)):
        raise ValueError(f"{path}: ModelPixelScale {tuple(scale)} is not a positive pixel size")
    i, j, _, x, y, _ = (float(v) for v in tie[:6])
    x0, y0 = x - i * sx, y + j * sy
    keys = _geo_keys(tags)
    if keys.get(RASTER_TYPE_KEY, 1) == 2:  # PixelIsPoint: the tiepoint is a pixel centre
        x0, y0 = x0 - sx / 2.0, y0 + sy / 2.0
    return Georef(x0, y0, sx, sy, geotiff_metres_per_unit(keys.get(LINEAR_UNITS_KEY)))


EIGHT_BIT_MODES = ("L", "LA", "P", "RGB", "RGBA")


def _read_pixels(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(H, W, 3) RGB in [0, 1] and the (H, W) mask of pixels with data (alpha > 0, not GDAL no-data)."""
    from PIL import Image

    with Image.open(path) as im:
        if im.mode not in EIGHT_BIT_MODES:
            raise ValueError(f"{path}: {im.mode} pixels; an 8-bit RGB, RGBA or grey orthophoto is expected")
        text = (getattr(im, "tag_v2", {}) or {}).get(GDAL_NODATA)
        alpha = im.mode in ("LA", "RGBA") or "transparency" in im.info
        pixels = np.asarray(im.convert("RGBA" if alpha else "RGB"))
    valid = pixels[:, :, 3] > 0 if alpha else np.ones(pixels.shape[:2], dtype=bool)
    try:
        nodata = float(str(text).strip("\x00 ")) if text is not None else None
    except ValueError:
        nodata = None
    if nodata is not None:
        valid &= ~np.all(pixels[:, :, :3] == nodata, axis=2)
    return pixels[:, :, :3].astype(np.float32) / 255.0, valid


def colour_from_ortho(cloud: PointCloud, path: Path) -> PointCloud:
    """The survey's points that lie on the orthophoto (in metres, the survey's map coordinates),
    each coloured by the photo's bilinear sample under it; points off the photo or on its no-data
    are dropped. ValueError when fewer than MIN_OVERLAP_POINTS overlap (with both extents)."""
    path = Path(path)
    ref = read_georef(path)
    rgb, valid = _read_pixels(path)
    h, w = rgb.shape[:2]
    col, row = ref.to_pixel(cloud.xyz[:, 0], cloud.xyz[:, 1])
    inside = (col >= -0.5) & (col < w - 0.5) & (row >= -0.5) & (row < h - 0.5)
    ci = np.clip(np.round(col[inside]).astype(np.int64), 0, w - 1)
    ri = np.clip(np.round(row[inside]).astype(np.int64), 0, h - 1)
    inside[np.flatnonzero(inside)[~valid[ri, ci]]] = False
    if inside.sum() < MIN_OVERLAP_POINTS:
        bx = ref.bounds_m(w, h)
        lo, hi = cloud.xyz[:, :2].min(axis=0), cloud.xyz[:, :2].max(axis=0)
        raise ValueError(
            f"{path}: only {int(inside.sum())} survey points lie on the orthophoto (it covers x "
            f"{bx[0]:.1f}..{bx[2]:.1f}, y {bx[1]:.1f}..{bx[3]:.1f} m; the survey x {lo[0]:.1f}..{hi[0]:.1f}, "
            f"y {lo[1]:.1f}..{hi[1]:.1f} m); both must be in the same coordinate system"
        )
    colours = bilinear(rgb, col[inside], row[inside])

    def keep(a: np.ndarray | None) -> np.ndarray | None:
        return None if a is None else a[inside]

    return replace(
        cloud,
        xyz=cloud.xyz[inside],
        rgb=np.clip(colours, 0.0, 1.0).astype(np.float32),
        intensity=keep(cloud.intensity),
        classification=keep(cloud.classification),
        faces=None if cloud.faces is None else _faces_within(cloud.faces, inside),
    )


def _faces_within(faces: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """The faces whose three vertices are kept, renumbered to the kept vertices."""
    whole = keep[faces].all(axis=1)
    remap = np.cumsum(keep) - 1
    return remap[faces[whole]]
