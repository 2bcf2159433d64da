"""Geometric safety labels (the paper's rules) and their transfer to a label mesh.

A point is unsafe where verticality > 0.01, surface variation > 0.002, or a manual override applies
(a point class such as LAS class 9 water, or a polygon). The binary label is rasterised on a 2.5D
grid (any unsafe point makes its cell unsafe; cells farther than `coverage_m` from every point are
outside the survey and unsafe, and so is a margin of `edge_margin_m` inside its edge),
Gaussian-smoothed (sigma 2 m), and sampled at the mesh vertices: the label mesh's grey level.
A rendered pixel is safe where that level is above `safe_level` (the paper thresholds the rendered
label at 128/255). Unlike plain smoothing, a cell unsafe before smoothing
stays unsafe (see smooth_label_grid).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.ndimage import distance_transform_edt, gaussian_filter, map_coordinates
from scipy.spatial import cKDTree

from .features import FeatureOptions, compute_features, neighbour_spacing, sample_surface
from .mesh import SurfaceMesh


@dataclass(frozen=True)
class LabelOptions:
    """Thresholds and smoothing of the safety label."""

    verticality_max: float = 0.01  # unsafe above this 1 - |n_z| (about 8.1 degrees of slope)
    variation_max: float = 0.002  # unsafe above this lambda3 / sum(lambda)
    sigma_m: float = 2.0  # Gaussian smoothing of the label over the surface
    cell_m: float = 0.25  # label grid cell
    label_spacing_m: float = 0.25  # spacing of the labelled surface points
    coverage_m: float = 0.5  # farther than this from any labelled point: outside the survey
    edge_margin_m: float = 1.0  # the survey's last metre before the outside is unsafe
    safe_level: float = 0.5  # smoothed label above this is safe (paper: 128/255)
    keep_hard_unsafe: bool = True  # smoothing may not turn an unsafe cell safe (thin posts survive)


@dataclass
class LabelledPoints:
    """The uniform surface points and their features; `label` 1 = safe, 0 = unsafe."""

    xyz: np.ndarray
    verticality: np.ndarray
    surface_variation: np.ndarray
    override: np.ndarray
    label: np.ndarray

    def save(self, path: Path, origin: np.ndarray) -> None:
        """Write the npz the `label` command documents (xyz in survey coordinates)."""
        np.savez_compressed(
            path,
            xyz=self.xyz + origin,
            verticality=self.verticality.astype(np.float32),
            surface_variation=self.surface_variation.astype(np.float32),
            override=self.override,
            label=self.label.astype(np.uint8),
        )


@dataclass
class LabelGrid:
    """The smoothed label on a regular x, y grid; row i is y = y0 + i * cell."""

    values: np.ndarray
    x0: float
    y0: float
    cell: float

    def sample(self, xy: np.ndarray) -> np.ndarray:
        """Bilinear lookup; outside the grid is 0 (unsafe)."""
        cols = (xy[:, 0] - self.x0) / self.cell
        rows = (xy[:, 1] - self.y0) / self.cell
        return map_coordinates(self.values, [rows, cols], order=1, mode="constant", cval=0.0)


def geometric_label(
    verticality: np.ndarray, variation: np.ndarray, override: np.ndarray, opts: LabelOptions
) -> np.ndarray:
    """1 where safe: low verticality, low surface variation and no manual override."""
    unsafe = (verticality > opts.verticality_max) | (variation > opts.variation_max) | override
    return (~unsafe).astype(np.uint8)


def smooth_label_grid(xyz: np.ndarray, label: np.ndarray, opts: LabelOptions) -> LabelGrid:
    """Rasterise the binary label (unsafe wins within a cell, empty cells take the nearest point's
    label, cells beyond `coverage_m` are outside and unsafe, and so are the cells within
    `edge_margin_m` of the outside: nothing is known beyond the edge), then Gaussian-smooth it.

    With `keep_hard_unsafe` the result is min(smoothed, raw): smoothing only softens and widens the
    unsafe areas. Plain smoothing (the paper's) erases objects narrower than about sigma: an unsafe
    disc of radius 2 m (what a post makes at the 2 m variation radius) smooths to 0.58 at its centre
    with sigma 2 m, above the 0.5 threshold, i.e. "safe"."""
    margin = 3.0 * opts.sigma_m + opts.cell_m
    x0, y0 = xyz[:, 0].min() - margin, xyz[:, 1].min() - margin
    nx = int(np.ceil((xyz[:, 0].max() + margin - x0) / opts.cell_m)) + 1
    ny = int(np.ceil((xyz[:, 1].max() + margin - y0) / opts.cell_m)) + 1
    gx, gy = np.meshgrid(x0 + np.arange(nx) * opts.cell_m, y0 + np.arange(ny) * opts.cell_m)
    centres = np.stack([gx.ravel(), gy.ravel()], axis=1)
    dist, nearest = cKDTree(xyz[:, :2]).query(centres, distance_upper_bound=opts.coverage_m, workers=-1)
    inside = np.isfinite(dist)
    grid = np.zeros(nx * ny, dtype=np.float32)
    grid[inside] = label[nearest[inside]]
    if opts.edge_margin_m > 0:
        to_outside = distance_transform_edt(inside.reshape(ny, nx)) * opts.cell_m
        grid[to_outside.ravel() <= opts.edge_margin_m] = 0.0
    col = np.clip(np.round((xyz[:, 0] - x0) / opts.cell_m).astype(np.int64), 0, nx - 1)
    row = np.clip(np.round((xyz[:, 1] - y0) / opts.cell_m).astype(np.int64), 0, ny - 1)
    unsafe = label == 0
    grid[(row * nx + col)[unsafe]] = 0.0
    values = grid.reshape(ny, nx)
    if opts.sigma_m > 0:
        smoothed = gaussian_filter(values, opts.sigma_m / opts.cell_m, mode="constant", cval=0.0)
        values = np.minimum(smoothed, values) if opts.keep_hard_unsafe else smoothed
    return LabelGrid(values=values.astype(np.float32), x0=float(x0), y0=float(y0), cell=opts.cell_m)


def load_polygons(path: Path) -> list[np.ndarray]:
    """Read unsafe polygons: JSON `{"unsafe": [[[x, y], ...], ...]}` in survey coordinates."""
    try:
        data = json.loads(Path(path).read_text())
        polys = [np.asarray(p, dtype=np.float64).reshape(-1, 2) for p in data["unsafe"]]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f'{path}: not a polygon file ({{"unsafe": [[[x, y], ...]]}}): {exc}') from exc
    if any(len(p) < 3 for p in polys):
        raise ValueError(f"{path}: every polygon needs at least 3 vertices")
    return polys


def polygon_mask(xy: np.ndarray, polygons: list[np.ndarray]) -> np.ndarray:
    """True for points inside any polygon (even-odd rule, vectorised ray crossing)."""
    inside = np.zeros(len(xy), dtype=bool)
    for poly in polygons:
        x1, y1 = poly[:, 0], poly[:, 1]
        x2, y2 = np.roll(x1, -1), np.roll(y1, -1)
        for a, b, c, d in zip(x1, y1, x2, y2, strict=True):
            crosses = (b > xy[:, 1]) != (d > xy[:, 1])
            with np.errstate(divide="ignore", invalid="ignore"):
                xcross = a + (xy[:, 1] - b) * (c - a) / (d - b)
            inside ^= crosses & (xy[:, 0] < xcross)
    return inside


def label_mesh(
    mesh: SurfaceMesh,
    rng: np.random.Generator,
    label_opts: LabelOptions | None = None,
    feature_opts: FeatureOptions | None = None,
) -> tuple[LabelledPoints, LabelGrid]:
    """Resample the mesh uniformly (one sample per neighbourhood scale and one of labelled points),
    compute features and labels, and set `mesh.safety` per vertex.

    A resampled point inherits the manual override if any vertex of its triangle has it.
    """
    label_opts = label_opts or LabelOptions()
    feature_opts = feature_opts or FeatureOptions()
    spacing_v, spacing_s = neighbour_spacing(feature_opts)
    cloud_v, _ = sample_surface(mesh.vertices, mesh.faces, spacing_v, rng)
    cloud_s, _ = sample_surface(mesh.vertices, mesh.faces, spacing_s, rng)
    query, qface = sample_surface(mesh.vertices, mesh.faces, label_opts.label_spacing_m, rng)
    feats = compute_features(query, cloud_v, cloud_s, feature_opts)
    override = mesh.override[mesh.faces[qface]].any(axis=1)
    label = geometric_label(feats.verticality, feats.surface_variation, override, label_opts)
    grid = smooth_label_grid(query, label, label_opts)
    mesh.safety = grid.sample(mesh.vertices[:, :2]).astype(np.float32)
    # Overridden vertices stay unsafe even where smoothing lifts them (a narrow river).
    mesh.safety[mesh.override] = np.minimum(mesh.safety[mesh.override], 0.0)
    points = LabelledPoints(query, feats.verticality, feats.surface_variation, override, label)
    return points, grid
