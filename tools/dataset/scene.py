"""Labelled scenes to render: the procedural terrain, or a real survey sliced into chunks, each
turned into a SurfaceMesh whose `safety` is the smoothed geometric label (the label mesh)."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .features import FeatureOptions
from .geotiff import colour_from_ortho
from .labels import LabelledPoints, LabelOptions, label_mesh, load_polygons, polygon_mask
from .mesh import NO_MATERIAL, SurfaceMesh, chunks, delaunay_25d, in_bounds
from .survey import PointCloud, intensity_gray, load_survey, shaded_relief
from .terrain import TerrainOptions, generate_terrain

MIN_SURVEYED = 0.1  # chunks with less of their area surveyed are skipped: a camera aimed there sees holes


def surveyed_share(xy: np.ndarray, bounds: tuple[float, float, float, float]) -> float:
    """Share of the 1 m cells of `bounds` that hold at least one of the points `xy` (at least 10)."""
    if len(xy) < 10:
        return 0.0
    xmin, ymin, xmax, ymax = bounds
    cells = np.unique(np.floor(xy - [xmin, ymin]).astype(np.int64), axis=0)
    return len(cells) / max(1.0, np.ceil(xmax - xmin) * np.ceil(ymax - ymin))


@dataclass(frozen=True)
class SurveyOptions:
    """How a real survey becomes label meshes."""

    unsafe_classes: tuple[int, ...] = (9,)  # LAS classes forced unsafe (9 = water)
    polygons: Path | None = None  # JSON {"unsafe": [[[x, y], ...]]} in survey coordinates
    chunk_m: float = 80.0  # slice side; each slice is meshed, labelled and rendered on its own
    max_edge_m: float | None = None  # drop longer Delaunay triangles (default 5x median edge)
    units_per_metre: float | None = None  # override the LAS unit detection
    mesh_cell_m: float | None = None  # point clouds: one point per cell before triangulating (None: auto)
    mesh_height: str = "median"  # which point of a cell: "median" (denoise) or "top" (canopy surface)
    colour_from: Path | None = None  # a GeoTIFF orthophoto: colour the points from it, keep its overlap


@dataclass
class LabelledScene:
    """One label mesh plus where cameras may aim (the chunk's own area)."""

    source: str
    mesh: SurfaceMesh
    aim_bounds: tuple[float, float, float, float]
    points: LabelledPoints | None = field(default=None, repr=False)


def procedural_scene(
    seed: int, terrain: TerrainOptions, labels: LabelOptions, features: FeatureOptions
) -> LabelledScene:
    """The procedural terrain for `seed`, labelled from its geometry."""
    mesh = generate_terrain(seed, terrain)
    points, _ = label_mesh(mesh, np.random.default_rng(seed), labels, features)
    margin = 2.0
    xmin, ymin, xmax, ymax = mesh.bounds_xy
    aim = (xmin + margin, ymin + margin, xmax - margin, ymax - margin)
    return LabelledScene(f"procedural:{seed}", mesh, aim, points)


class SurveySlices:
    """A loaded survey and its non-empty chunks; iterating meshes and labels one chunk at a time, so
    only one chunk's mesh and features are in memory at once."""

    def __init__(
        self, path: Path, opts: SurveyOptions, labels: LabelOptions, features: FeatureOptions, seed: int
    ) -> None:
        self.path = Path(path)
        self.opts, self.labels, self.features, self.seed = opts, labels, features, seed
        cloud = load_survey(self.path, opts.units_per_metre)
        if opts.colour_from is not None:
            cloud = colour_from_ortho(cloud, opts.colour_from)
        self.origin = np.floor(cloud.xyz.min(axis=0))
        cloud.xyz = cloud.xyz - self.origin
        override = np.zeros(len(cloud.xyz), dtype=bool)
        if cloud.classification is not None and opts.unsafe_classes:
            override |= np.isin(cloud.classification, opts.unsafe_classes)
        if opts.polygons is not None:
            polys = [p - self.origin[:2] for p in load_polygons(opts.polygons)]
            override |= polygon_mask(cloud.xyz[:, :2], polys)
        self.cloud, self.override, self.colors = cloud, override, _appearance(cloud)
        lo, hi = cloud.xyz[:, :2].min(axis=0), cloud.xyz[:, :2].max(axis=0)
        margin = features.variation_radius + 3.0 * labels.sigma_m + labels.coverage_m + labels.edge_margin_m
        self.chunks = [
            c
            for c in chunks((lo[0], lo[1], hi[0], hi[1]), opts.chunk_m, margin)
            if surveyed_share(cloud.xyz[in_bounds(cloud.xyz[:, :2], c.inner), :2], c.inner) >= MIN_SURVEYED
        ]

    def __len__(self) -> int:
        return len(self.chunks)

    def __iter__(self) -> Iterator[LabelledScene]:
        for k, chunk in enumerate(self.chunks):
            mesh = _chunk_mesh(self.cloud, self.colors, self.override, chunk.outer, self.opts)
            mesh.origin = self.origin
            if self.colors is None:
                mesh.colors = shaded_relief(mesh.vertices, mesh.faces)
            points, _ = label_mesh(mesh, np.random.default_rng([self.seed, k]), self.labels, self.features)
            inner = in_bounds(points.xyz[:, :2], chunk.inner)
            points = LabelledPoints(*(a[inner] for a in vars(points).values()))
            yield LabelledScene(f"{self.path.name}#{k}", mesh, chunk.inner, points)


def _appearance(cloud: PointCloud) -> np.ndarray | None:
    """RGB, else stretched intensity, else None (shaded relief after meshing)."""
    if cloud.rgb is not None:
        return cloud.rgb
    if cloud.intensity is not None:
        return intensity_gray(cloud.intensity)
    return None


def _chunk_mesh(
    cloud: PointCloud,
    colors: np.ndarray | None,
    override: np.ndarray,
    bounds: tuple[float, float, float, float],
    opts: SurveyOptions,
) -> SurfaceMesh:
    """The mesh of the points inside `bounds`."""
    sel = in_bounds(cloud.xyz[:, :2], bounds)
    if cloud.faces is not None:
        keep = sel[cloud.faces].all(axis=1)
        remap = np.cumsum(sel) - 1
        faces = remap[cloud.faces[keep]]
    else:
        idx = np.flatnonzero(sel)
        sel = np.zeros_like(sel)
        cell = opts.mesh_cell_m or auto_mesh_cell(cloud.xyz[idx])
        sel[idx[point_per_cell(cloud.xyz[idx], cell, opts.mesh_height)]] = True
        faces = delaunay_25d(cloud.xyz[sel, :2], opts.max_edge_m)
    n = int(sel.sum())
    return SurfaceMesh(
        vertices=cloud.xyz[sel],
        faces=faces,
        colors=colors[sel] if colors is not None else np.full((n, 3), 0.5, dtype=np.float32),
        material=np.full(n, NO_MATERIAL),
        override=override[sel],
    )


def auto_mesh_cell(xyz: np.ndarray) -> float:
    """1.5 / sqrt(point density) over the occupied 1 m cells, at least 0.1 m: dense ground scans keep
    their detail, sparse airborne scans lose the ground/canopy zig-zag of neighbouring returns."""
    occupied = len(np.unique(np.floor(xyz[:, :2]).astype(np.int64), axis=0))
    return max(0.1, 1.5 / float(np.sqrt(len(xyz) / max(occupied, 1))))


def point_per_cell(xyz: np.ndarray, cell: float, height: str = "median") -> np.ndarray:
    """Indices (sorted) of one point per x, y cell: the median-height one or the top one.

    Before a 2.5D triangulation this removes what makes the mesh spiky: several returns and strip
    overlap at nearly the same x, y, and single-point noise. "median" keeps the surface itself,
    "top" the upper envelope (tree canopies as a drone would meet them).
    """
    if height not in ("median", "top"):
        raise ValueError(f"mesh height must be 'median' or 'top', not {height!r}")
    c = np.floor((xyz[:, :2] - xyz[:, :2].min(axis=0)) / cell).astype(np.int64)
    key = c[:, 0] * (int(c[:, 1].max()) + 1) + c[:, 1]
    order = np.lexsort((xyz[:, 2], key))
    k = key[order]
    starts = np.flatnonzero(np.r_[True, k[1:] != k[:-1]])
    ends = np.r_[starts[1:], len(k)]
    pick = (starts + ends - 1) // 2 if height == "median" else ends - 1
    return np.sort(order[pick])
