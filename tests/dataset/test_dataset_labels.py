"""Label rules: thresholds, overrides, smoothing, outside-survey, and the label mesh."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tools.dataset.labels import (
    LabelOptions,
    geometric_label,
    label_mesh,
    load_polygons,
    polygon_mask,
    smooth_label_grid,
)
from tools.dataset.mesh import NO_MATERIAL, SurfaceMesh, box_mesh, grid_faces, merge


def flat_grid(size: float, spacing: float) -> np.ndarray:
    n = round(size / spacing) + 1
    g = np.mgrid[0:n, 0:n].reshape(2, -1).T[:, ::-1] * spacing
    return np.column_stack([g, np.zeros(len(g))])


def ground(size: float = 30.0, spacing: float = 0.25) -> SurfaceMesh:
    n = round(size / spacing) + 1
    v = flat_grid(size, spacing)
    return SurfaceMesh(
        v, grid_faces(n, n), np.full((len(v), 3), 0.5), np.full(len(v), NO_MATERIAL), np.zeros(len(v), bool)
    )


def test_thresholds_are_strict_and_configurable() -> None:
    opts = LabelOptions()
    vert = np.array([0.0, 0.01, 0.0101, 0.0, 0.0, 0.0])
    var = np.array([0.0, 0.0, 0.0, 0.002, 0.00201, 0.0])
    over = np.array([False, False, False, False, False, True])
    np.testing.assert_array_equal(geometric_label(vert, var, over, opts), [1, 1, 0, 1, 0, 0])
    loose = LabelOptions(verticality_max=0.02, variation_max=0.01)
    np.testing.assert_array_equal(geometric_label(vert, var, over, loose), [1, 1, 1, 1, 1, 0])


def test_smoothing_softens_edges_but_keeps_hard_unsafe_cells() -> None:
    pts = flat_grid(40.0, 0.25)
    label = np.ones(len(pts), np.uint8)
    post = np.hypot(pts[:, 0] - 20, pts[:, 1] - 20) < 0.3  # a thin unsafe object
    label[post] = 0
    kept = smooth_label_grid(pts, label, LabelOptions())
    plain = smooth_label_grid(pts, label, LabelOptions(keep_hard_unsafe=False))
    centre = np.array([[20.0, 20.0]])
    assert kept.sample(centre)[0] == 0.0
    assert plain.sample(centre)[0] > 0.5  # the paper's plain smoothing erases it
    far = np.array([[10.0, 10.0]])
    assert kept.sample(far)[0] > 0.99


def test_outside_the_survey_is_unsafe() -> None:
    pts = flat_grid(20.0, 0.25)
    grid = smooth_label_grid(pts, np.ones(len(pts), np.uint8), LabelOptions())
    inside = grid.sample(np.array([[10.0, 10.0], [5.0, 10.0]]))
    edge = grid.sample(np.array([[0.0, 10.0], [19.8, 10.0], [10.0, 20.0]]))
    outside = grid.sample(np.array([[-3.0, 10.0], [10.0, 25.0], [-100.0, 0.0]]))
    assert (inside > 0.9).all()
    assert (edge < 0.5).all()
    assert (outside == 0.0).all()


def test_polygon_mask_and_file(tmp_path: Path) -> None:
    square = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]])
    pts = np.array([[1.0, 1.0], [3.9, 0.1], [5.0, 1.0], [-0.1, 2.0], [2.0, 4.5]])
    np.testing.assert_array_equal(polygon_mask(pts, [square]), [True, True, False, False, False])
    path = tmp_path / "lake.json"
    path.write_text(json.dumps({"unsafe": [square.tolist()]}))
    np.testing.assert_array_equal(load_polygons(path)[0], square)
    path.write_text('{"lakes": []}')
    with pytest.raises(ValueError, match="polygon file"):
        load_polygons(path)


def test_label_mesh_marks_a_box_and_overridden_water_unsafe(rng: np.random.Generator) -> None:
    mesh = ground()
    water = np.hypot(mesh.vertices[:, 0] - 8, mesh.vertices[:, 1] - 22) < 3.0
    mesh.override = water
    bv, bf = box_mesh(np.array([22.0, 8.0, 0.0]), np.array([0.5, 0.3, 1.8]))  # a person
    person = SurfaceMesh(bv, bf, np.zeros((8, 3)), np.full(8, NO_MATERIAL), np.zeros(8, bool))
    mesh = merge([mesh, person])
    points, grid = label_mesh(mesh, rng)
    at = grid.sample(np.array([[22.0, 8.0], [8.0, 22.0], [15.0, 15.0], [22.0, 9.6]]))
    assert at[0] < 0.5, "person"
    assert at[1] < 0.5, "water (override)"
    assert at[2] > 0.9, "open flat ground"
    assert at[3] < 0.5, "within the 2 m surface-variation radius of the person"
    assert points.override[np.hypot(points.xyz[:, 0] - 8, points.xyz[:, 1] - 22) < 2.0].all()
    assert mesh.safety is not None and mesh.safety[: len(water)][water].max() == 0.0


def test_labelled_points_save(tmp_path: Path, rng: np.random.Generator) -> None:
    mesh = ground(size=10.0)
    points, _ = label_mesh(mesh, rng)
    points.save(tmp_path / "p.npz", np.array([100.0, 200.0, 5.0]))
    data = np.load(tmp_path / "p.npz")
    assert set(data.files) >= {"xyz", "verticality", "surface_variation", "label"}
    np.testing.assert_allclose(data["xyz"].min(axis=0)[:2], [100.0, 200.0], atol=0.3)
    assert set(np.unique(data["label"])) <= {0, 1}
