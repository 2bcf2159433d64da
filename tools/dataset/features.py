"""Geometric features of a surface: uniform resampling, PCA normals, verticality, surface variation.

Verticality is 1 - |n_z| of the local-plane normal (radius 0.5 m in the paper), surface variation is
lambda3 / (lambda1 + lambda2 + lambda3) of the local covariance (radius 2 m). Neighbourhoods come from a
cKDTree over a voxel-thinned copy of the surface (about 50 points per disc), queried in chunks so memory
stays bounded whatever the number of query points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .progress import progress

MIN_NEIGHBOURS = 5  # fewer points than this in a ball: feature unknown, reported as unsafe


@dataclass(frozen=True)
class FeatureOptions:
    """Radii of the two neighbourhoods and how densely each is sampled."""

    verticality_radius: float = 0.5  # metres; normal estimated over this ball
    variation_radius: float = 2.0  # metres; surface variation over this ball
    points_per_radius: float = 4.0  # neighbour cloud spacing = radius / this (about 50 points per disc)
    max_neighbours: int = 64  # k cap per ball (nearest first)
    chunk: int = 10000  # query points per batch (bounds memory: about 60 MiB of working arrays)


@dataclass
class Features:
    """Per query point: unit normal (n_z >= 0), verticality, surface variation, neighbour counts."""

    normals: np.ndarray
    verticality: np.ndarray
    surface_variation: np.ndarray


def voxel_thin(points: np.ndarray, voxel: float) -> np.ndarray:
    """Indices keeping one point per voxel of side `voxel` (the first in input order): uniform density."""
    cells = np.floor((points - points.min(axis=0)) / voxel).astype(np.int64)
    dims = cells.max(axis=0) + 1
    keys = (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]
    _, first = np.unique(keys, return_index=True)
    return np.sort(first)


def sample_surface(
    vertices: np.ndarray, faces: np.ndarray, spacing: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Area-uniform random points on a triangle mesh, one per spacing^2 on average: (points, face).

    This is CloudCompare's "sample points on mesh", the paper's resampling: density no longer depends
    on scan overlap or photogrammetric fuzz. (Voxel thinning would bias roughness upwards: it keeps
    extra points wherever noise straddles a voxel boundary in z.)
    """
    tri = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    cdf = np.cumsum(area)
    count = max(1, int(cdf[-1] / (spacing * spacing)))
    face = np.minimum(np.searchsorted(cdf, rng.random(count) * cdf[-1], side="right"), len(faces) - 1)
    r1, r2 = rng.random(count), rng.random(count)
    flip = r1 + r2 > 1.0
    r1[flip], r2[flip] = 1.0 - r1[flip], 1.0 - r2[flip]
    t = tri[face]
    pts = t[:, 0] + r1[:, None] * (t[:, 1] - t[:, 0]) + r2[:, None] * (t[:, 2] - t[:, 0])
    return pts, face


def local_pca(
    query: np.ndarray, cloud: np.ndarray, radius: float, opts: FeatureOptions, desc: str = "pca"
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eigenvalues (ascending, N x 3), smallest eigenvector (N x 3) and neighbour count of each ball.

    Coordinates are taken relative to each query point before the covariance, so survey offsets do not
    cost precision.
    """
    tree = cKDTree(cloud)
    k = min(opts.max_neighbours, len(cloud))
    n = len(query)
    evals = np.zeros((n, 3))
    evecs = np.zeros((n, 3))
    counts = np.zeros(n, dtype=np.int64)
    starts = range(0, n, opts.chunk)
    for s in progress(starts, desc, total=len(starts)):
        q = query[s : s + opts.chunk]
        dist, idx = tree.query(q, k=k, distance_upper_bound=radius, workers=-1)
        dist = dist.reshape(len(q), -1)
        idx = idx.reshape(len(q), -1)
        valid = np.isfinite(dist)
        idx = np.where(valid, idx, 0)
        cnt = valid.sum(axis=1)
        denom = np.maximum(cnt, 1)
        rel = (cloud[idx] - q[:, None, :]) * valid[..., None]
        mean = rel.sum(axis=1) / denom[:, None]
        second = np.matmul(rel.transpose(0, 2, 1), rel) / denom[:, None, None]
        cov = second - mean[:, :, None] * mean[:, None, :]
        vals, vecs = np.linalg.eigh(cov)
        evals[s : s + len(q)] = np.clip(vals, 0.0, None)
        evecs[s : s + len(q)] = vecs[:, :, 0]
        counts[s : s + len(q)] = cnt
    return evals, evecs, counts


def compute_features(
    query: np.ndarray, vert_cloud: np.ndarray, var_cloud: np.ndarray, opts: FeatureOptions | None = None
) -> Features:
    """Verticality over `vert_cloud` (radius opts.verticality_radius) and surface variation over
    `var_cloud` (opts.variation_radius), both uniform samples of the surface (about
    `points_per_radius` points per radius: see neighbour_spacing).

    Balls with too few neighbours get verticality 1 and surface variation 1/3 (the maxima): unknown
    geometry is unsafe.
    """
    opts = opts or FeatureOptions()
    _, normals, cnt_v = local_pca(query, vert_cloud, opts.verticality_radius, opts, "normals")
    normals = normals * np.where(normals[:, 2] < 0, -1.0, 1.0)[:, None]
    verticality = 1.0 - np.abs(normals[:, 2])
    evals, _, cnt_s = local_pca(query, var_cloud, opts.variation_radius, opts, "variation")
    total = evals.sum(axis=1)
    variation = np.where(total > 0, evals[:, 0] / np.where(total > 0, total, 1.0), 0.0)
    verticality[cnt_v < MIN_NEIGHBOURS] = 1.0
    variation[cnt_s < MIN_NEIGHBOURS] = 1.0 / 3.0
    return Features(normals=normals, verticality=verticality, surface_variation=variation)


def neighbour_spacing(opts: FeatureOptions) -> tuple[float, float]:
    """Sample spacing of the verticality and of the variation neighbour clouds."""
    return opts.verticality_radius / opts.points_per_radius, opts.variation_radius / opts.points_per_radius


def features_of_cloud(query: np.ndarray, surface: np.ndarray, opts: FeatureOptions | None = None) -> Features:
    """Features over one dense, already uniform cloud (a regular grid, say), thinned per radius."""
    opts = opts or FeatureOptions()
    sv, ss = neighbour_spacing(opts)
    return compute_features(query, surface[voxel_thin(surface, sv)], surface[voxel_thin(surface, ss)], opts)
