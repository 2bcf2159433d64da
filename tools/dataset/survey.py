"""Real surveys: LAS/LAZ point clouds (laspy, lazrs for LAZ), PLY point clouds and PLY/OBJ meshes
(trimesh). Appearance comes from RGB when present, else intensity, else a shaded relief."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

US_SURVEY_FOOT = 1200.0 / 3937.0
_GEOTIFF_UNITS = {9001: 1.0, 9002: 0.3048, 9003: US_SURVEY_FOOT}  # EPSG linear unit codes
POINT_SUFFIXES = (".las", ".laz")
MESH_SUFFIXES = (".ply", ".obj")


@dataclass
class PointCloud:
    """Survey points in metres (survey coordinates) and whatever appearance they carry."""

    xyz: np.ndarray
    rgb: np.ndarray | None = None  # (N, 3) in [0, 1]
    intensity: np.ndarray | None = None  # (N,) raw
    classification: np.ndarray | None = None  # (N,) LAS classes
    faces: np.ndarray | None = None  # present when the file was a mesh


def load_survey(path: Path, units_per_metre: float | None = None) -> PointCloud:
    """Load a LAS/LAZ/PLY/OBJ survey, converting coordinates to metres.

    LAS files in feet are detected from their GeoTIFF ProjLinearUnits key; `units_per_metre`
    overrides (e.g. 3.28084 for international feet in a file that does not say).
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such survey file")
    suffix = path.suffix.lower()
    if suffix in POINT_SUFFIXES:
        cloud, detected = _load_las(path)
    elif suffix in MESH_SUFFIXES:
        cloud, detected = _load_trimesh(path), 1.0
    else:
        raise ValueError(
            f"{path}: unsupported survey format (use {', '.join(POINT_SUFFIXES + MESH_SUFFIXES)})"
        )
    metres_per_unit = 1.0 / units_per_metre if units_per_metre else detected
    cloud.xyz = cloud.xyz * metres_per_unit
    if len(cloud.xyz) < 3:
        raise ValueError(f"{path}: fewer than 3 points")
    return cloud


def _load_las(path: Path) -> tuple[PointCloud, float]:
    import laspy

    try:
        las = laspy.read(path)
    except Exception as exc:  # laspy raises many types for corrupt or LAZ-without-backend files
        raise ValueError(
            f"{path}: cannot read LAS/LAZ ({exc}); LAZ needs `pip install laspy[lazrs]`"
        ) from exc
    xyz = np.column_stack([np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)]).astype(np.float64)
    names = set(las.point_format.dimension_names)
    rgb = None
    if {"red", "green", "blue"} <= names:
        raw = np.column_stack([las.red, las.green, las.blue]).astype(np.float32)
        if raw.max() > 0:
            rgb = raw / (65535.0 if raw.max() > 255 else 255.0)
    intensity = np.asarray(las.intensity, dtype=np.float32) if "intensity" in names else None
    if intensity is not None and intensity.max() <= intensity.min():
        intensity = None
    cls = np.asarray(las.classification, dtype=np.int16) if "classification" in names else None
    return PointCloud(xyz, rgb, intensity, cls), _las_metres_per_unit(las)


def geotiff_metres_per_unit(code: int | None) -> float:
    """Metres per unit of a GeoTIFF ProjLinearUnits code (EPSG 9001 m, 9002 ft, 9003 US ft), else 1."""
    return _GEOTIFF_UNITS.get(int(code), 1.0) if code is not None else 1.0


def _las_metres_per_unit(las) -> float:
    """Metres per coordinate unit from the GeoKey directory (ProjLinearUnits 3076), default 1."""
    for vlr in las.header.vlrs:
        for key in getattr(vlr, "geo_keys", []):
            if key.id == 3076 and key.tiff_tag_location == 0:
                return geotiff_metres_per_unit(key.value_offset)
    return 1.0


def _load_trimesh(path: Path) -> PointCloud:
    import trimesh

    try:
        geom = trimesh.load(path, process=False)
    except Exception as exc:  # trimesh raises many types on malformed files
        raise ValueError(f"{path}: cannot read mesh/point cloud ({exc})") from exc
    if isinstance(geom, trimesh.Scene):
        geom = trimesh.util.concatenate(list(geom.geometry.values()))
    xyz = np.asarray(geom.vertices, dtype=np.float64)
    faces = np.asarray(geom.faces, dtype=np.int64) if isinstance(geom, trimesh.Trimesh) else None
    rgb = None
    colors = getattr(geom, "colors", None) if faces is None else None
    if faces is not None and geom.visual.kind == "vertex":
        colors = geom.visual.vertex_colors
    elif faces is not None and geom.visual.kind == "texture":
        colors = geom.visual.to_color().vertex_colors
    if colors is not None and len(colors) == len(xyz):
        c = np.asarray(colors, dtype=np.float32)[:, :3] / 255.0
        if np.ptp(c) > 0:
            rgb = c
    return PointCloud(xyz, rgb, faces=faces if faces is not None and len(faces) else None)


def intensity_gray(intensity: np.ndarray) -> np.ndarray:
    """Intensity stretched between its 2nd and 98th percentiles to [0.1, 0.9] gray, as RGB."""
    lo, hi = np.percentile(intensity, [2, 98])
    g = 0.1 + 0.8 * np.clip((intensity - lo) / max(hi - lo, 1e-6), 0.0, 1.0)
    return np.repeat(g[:, None], 3, axis=1).astype(np.float32)


def shaded_relief(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Hill-shade gray per vertex (sun from the north-west, 45 degrees up), as RGB."""
    tri = vertices[faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    vn = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(vn, faces[:, k], fn)
    vn /= np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-12)
    vn *= np.where(vn[:, 2] < 0, -1.0, 1.0)[:, None]
    sun = np.array([-0.5, 0.5, np.sqrt(0.5)])
    g = 0.15 + 0.75 * np.clip(vn @ sun, 0.0, 1.0)
    return np.repeat(g[:, None], 3, axis=1).astype(np.float32)
