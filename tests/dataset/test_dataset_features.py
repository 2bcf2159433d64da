"""Analytic surfaces: the features and thresholds behave as the math says."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from tools.dataset.features import FeatureOptions, features_of_cloud, sample_surface, voxel_thin
from tools.dataset.labels import LabelOptions, geometric_label
from tools.dataset.mesh import grid_faces

LIMIT_DEG = float(np.degrees(np.arccos(1.0 - 0.01)))  # verticality 0.01 <=> slope of 8.11 degrees


def plane_patch(
    slope_deg: float, yaw: float, rng: np.random.Generator, noise: float = 0.0, size: float = 8.0
):
    """A uniformly sampled tilted plane (spacing 0.1 m), its centre region as query points."""
    g = np.mgrid[-size / 2 : size / 2 : 0.1, -size / 2 : size / 2 : 0.1].reshape(2, -1).T
    z = np.tan(np.radians(slope_deg)) * (g[:, 0] * np.cos(yaw) + g[:, 1] * np.sin(yaw))
    pts = np.column_stack([g, z + rng.normal(0.0, noise, len(z)) if noise else z])
    centre = np.linalg.norm(g, axis=1) < 1.0
    return pts, pts[centre]


@settings(max_examples=15, deadline=None)
@given(slope=st.floats(0.0, 60.0), yaw=st.floats(0.0, 2 * np.pi))
def test_plane_verticality_is_one_minus_cos_slope(slope: float, yaw: float) -> None:
    surface, query = plane_patch(slope, yaw, np.random.default_rng(1))
    f = features_of_cloud(query, surface)
    np.testing.assert_allclose(f.verticality, 1.0 - np.cos(np.radians(slope)), atol=1e-6)
    assert np.all(f.surface_variation < 1e-9)


def test_tilted_plane_crosses_threshold_at_8_1_degrees() -> None:
    rng = np.random.default_rng(2)
    opts = LabelOptions()
    below = [LIMIT_DEG - 0.3, 5.0, 0.0]
    above = [LIMIT_DEG + 0.3, 12.0, 30.0]
    for slope in below + above:
        surface, query = plane_patch(slope, 0.7, rng)
        f = features_of_cloud(query, surface)
        label = geometric_label(f.verticality, f.surface_variation, np.zeros(len(query), bool), opts)
        assert label.all() == (slope in below), slope


def test_rough_patch_exceeds_variation_threshold_flat_does_not() -> None:
    rng = np.random.default_rng(3)
    # In a 2 m disc the in-plane variances are r^2/4 = 1 m^2 each, so variation ~ s^2 / 2: the
    # 0.002 threshold sits at s ~ 6 cm of roughness.
    for noise, rough in ((0.005, False), (0.02, False), (0.12, True), (0.3, True)):
        surface, query = plane_patch(3.0, 0.0, rng, noise=noise)
        f = features_of_cloud(query, surface)
        assert bool(np.median(f.surface_variation) > 0.002) == rough, noise
        if noise > 0.2:
            continue  # roughness comparable to the 0.5 m neighbour spacing: no simple closed form
        # Voxel thinning keeps extra points where noise straddles a voxel in z: a mild upward bias.
        np.testing.assert_allclose(np.median(f.surface_variation), noise**2 / (2 + 3 * noise**2), rtol=0.5)


def test_few_neighbours_are_unsafe() -> None:
    lonely = np.array([[0.0, 0.0, 0.0], [50.0, 0.0, 0.0]])
    f = features_of_cloud(lonely, lonely)
    assert np.all(f.verticality == 1.0)
    assert np.all(f.surface_variation > 0.3)


def test_voxel_thin_keeps_one_point_per_voxel(rng: np.random.Generator) -> None:
    pts = rng.uniform(0, 5, (20000, 3))
    keep = voxel_thin(pts, 0.5)
    cells = np.floor((pts[keep] - pts.min(axis=0)) / 0.5).astype(int)
    assert len(np.unique(cells, axis=0)) == len(keep) == 1000


def test_sample_surface_is_on_the_mesh_and_uniform(rng: np.random.Generator) -> None:
    n = 41
    g = np.mgrid[0:n, 0:n].reshape(2, -1).T[:, ::-1] * 0.25  # 10 m x 10 m
    verts = np.column_stack([g, 0.3 * g[:, 0]])  # z = 0.3 x
    pts, face = sample_surface(verts, grid_faces(n, n), 0.2, rng)
    np.testing.assert_allclose(pts[:, 2], 0.3 * pts[:, 0], atol=1e-9)
    area = 100.0 * np.sqrt(1 + 0.3**2)
    assert abs(len(pts) - area / 0.04) <= 1
    quarters = np.histogram(pts[:, 0], bins=4, range=(0, 10))[0]
    assert quarters.min() > 0.9 * quarters.max()
    assert face.max() < len(grid_faces(n, n))


def test_chunked_and_unchunked_features_agree(rng: np.random.Generator) -> None:
    surface, query = plane_patch(4.0, 0.2, rng, noise=0.05)
    a = features_of_cloud(query, surface, FeatureOptions(chunk=37))
    b = features_of_cloud(query, surface, FeatureOptions(chunk=100000))
    np.testing.assert_array_equal(a.verticality, b.verticality)
    np.testing.assert_array_equal(a.surface_variation, b.surface_variation)


def test_resampled_rough_mesh_matches_the_variation_formula(rng: np.random.Generator) -> None:
    """Through the mesh resampling (no voxel bias), variation ~ s^2 / (2 + s^2) for z-noise s."""
    from tools.dataset.features import compute_features, neighbour_spacing

    n = 161
    g = np.mgrid[0:n, 0:n].reshape(2, -1).T[:, ::-1] * 0.05  # 8 m x 8 m at 5 cm
    for s in (0.03, 0.06, 0.1):
        verts = np.column_stack([g, rng.normal(0.0, s, len(g))])
        faces = grid_faces(n, n)
        sv, ss = neighbour_spacing(FeatureOptions())
        cloud_v, _ = sample_surface(verts, faces, sv, rng)
        cloud_s, _ = sample_surface(verts, faces, ss, rng)
        query = np.array([[4.0, 4.0, 0.0], [3.5, 4.5, 0.0], [4.5, 3.5, 0.0]])
        f = compute_features(query, cloud_v, cloud_s)
        # Linear interpolation inside triangles averages the vertex noise: variance s^2 / 4 ... s^2.
        # About 50 neighbours per ball: allow 30% sampling error on the upper end.
        assert s**2 / 4 / 2 < np.median(f.surface_variation) < 1.3 * s**2 / 2, s
