"""The two real surveys in ../shared/data load, label and render end to end; mesh formats load.

The surveys are reference data beside this workplace's checkout, not in the repository: their
tests skip where ../shared/data is absent; the mesh-format and tiling tests run everywhere.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.ndimage import minimum_filter
from scipy.spatial import cKDTree

from tools.dataset.camera import CameraOptions, camera_from_target
from tools.dataset.features import FeatureOptions
from tools.dataset.labels import LabelOptions
from tools.dataset.render import Lighting, Renderer
from tools.dataset.scene import LabelledScene, SurveyOptions, SurveySlices, auto_mesh_cell, point_per_cell
from tools.dataset.survey import US_SURVEY_FOOT, load_survey

SHARED = Path(__file__).resolve().parents[2].parent / "shared"
LONE_STAR = SHARED / "data" / "lone-star.laz"
CROP = SHARED / "data" / "4_6_crop.las"
needs_lone_star = pytest.mark.shared("data/lone-star.laz")
needs_crop = pytest.mark.shared("data/4_6_crop.las")


@pytest.fixture(scope="module")
def lone_star() -> tuple[SurveySlices, LabelledScene]:
    slices = SurveySlices(LONE_STAR, SurveyOptions(), LabelOptions(), FeatureOptions(), seed=0)
    return slices, next(iter(slices))


def height_above_ground(all_xyz: np.ndarray, xyz: np.ndarray, cell: float = 2.0) -> np.ndarray:
    """Height above a local ground estimate: the lowest raw point in the 3x3 neighbouring 2 m cells."""
    lo = all_xyz[:, :2].min(axis=0)
    ij = np.floor((all_xyz[:, :2] - lo) / cell).astype(int)
    g = np.full(ij.max(axis=0)[::-1] + 1, np.inf)
    np.minimum.at(g, (ij[:, 1], ij[:, 0]), all_xyz[:, 2])
    g = minimum_filter(g, size=3)
    q = np.clip(np.floor((xyz[:, :2] - lo) / cell).astype(int), 0, np.array(g.shape[::-1]) - 1)
    return xyz[:, 2] - g[q[:, 1], q[:, 0]]


@needs_lone_star
def test_lone_star_loads_in_metres() -> None:
    cloud = load_survey(LONE_STAR)
    assert len(cloud.xyz) == 518862
    assert cloud.rgb is None and cloud.intensity is not None
    extent = np.ptp(cloud.xyz, axis=0)
    assert 30 < extent[0] < 35 and 38 < extent[1] < 44 and 14 < extent[2] < 17


@needs_lone_star
def test_lone_star_tree_row_unsafe_open_ground_safe(lone_star) -> None:
    """Measured (seed 0): tree points 100% unsafe; open ground about 55-60% safe (it is rough
    grass: the 0.002 variation threshold sits near its median)."""
    slices, scene = lone_star
    pts = scene.points
    hag = height_above_ground(slices.cloud.xyz, pts.xyz)
    tree = hag > 2.0
    dist_to_tree, _ = cKDTree(pts.xyz[tree, :2]).query(pts.xyz[:, :2])
    open_ground = (hag < 0.3) & (dist_to_tree > 4.0)
    assert tree.sum() > 1000 and open_ground.sum() > 500
    tree_unsafe = 1.0 - pts.label[tree].mean()
    open_safe = pts.label[open_ground].mean()
    print(f"lone-star: tree row {tree_unsafe:.3f} unsafe, open ground {open_safe:.3f} safe")
    assert tree_unsafe > 0.95
    assert open_safe > 0.5
    # The label mesh agrees: tree-top vertices unsafe.
    mesh_hag = height_above_ground(slices.cloud.xyz, scene.mesh.vertices)
    assert (scene.mesh.safety[mesh_hag > 2.0] <= 0.5).mean() > 0.95


@needs_lone_star
def test_lone_star_renders_image_and_mask(lone_star) -> None:
    _, scene = lone_star
    renderer = Renderer(scene.mesh)
    x0, y0, x1, y1 = scene.aim_bounds
    xy = np.array([[0.5 * (x0 + x1), 0.5 * (y0 + y1)]])
    z, _ = renderer.surface_at(xy)
    assert np.isfinite(z[0])
    cam = camera_from_target(
        np.array([xy[0, 0], xy[0, 1], z[0]]), 25.0, 0.3, 1.0, 0.0, CameraOptions(width=128, height=128)
    )
    view = renderer.render(cam, Lighting())
    gray, mask = view.gray(), view.mask()
    assert view.hit.mean() > 0.3 and gray[view.hit].std() > 0.02
    assert (mask == 0).any()
    assert set(np.unique(mask)) <= {0, 255}


@needs_crop
def test_sparse_crop_survey_end_to_end() -> None:
    """4_6_crop.las is in US survey feet (GeoKey 3076 = 9003), forest over hilly ground."""
    cloud = load_survey(CROP)
    np.testing.assert_allclose(np.ptp(cloud.xyz[:, 0]), 199.98 * US_SURVEY_FOOT, rtol=1e-6)
    # Cheaper settings for this sparse forest (a spiky canopy surface has 10x its footprint area).
    slices = SurveySlices(
        CROP,
        SurveyOptions(mesh_height="top"),
        LabelOptions(label_spacing_m=0.5),
        FeatureOptions(points_per_radius=2.0),
        seed=0,
    )
    scene = next(iter(slices))
    canopy = height_above_ground(slices.cloud.xyz, scene.points.xyz) > 3.0
    assert 1.0 - scene.points.label[canopy].mean() > 0.9
    renderer = Renderer(scene.mesh)
    z, _ = renderer.surface_at(np.array([[30.0, 30.0]]))
    cam = camera_from_target(
        np.array([30.0, 30.0, z[0]]), 25.0, 0.2, 0.0, 0.0, CameraOptions(width=96, height=96)
    )
    view = renderer.render(cam, Lighting())
    assert view.hit.mean() > 0.9 and view.gray()[view.hit].std() > 0.02
    assert (view.mask()[view.hit] == 0).mean() > 0.5


def test_ply_and_obj_meshes_load_with_their_faces(tmp_path: Path) -> None:
    import trimesh

    n = 21
    g = np.mgrid[0:n, 0:n].reshape(2, -1).T * 0.5
    from tools.dataset.mesh import grid_faces

    verts = np.column_stack([g[:, ::-1], 0.02 * g[:, 0]])
    mesh = trimesh.Trimesh(verts, grid_faces(n, n), process=False)
    mesh.visual.vertex_colors = np.tile([200, 100, 50, 255], (len(verts), 1))
    for suffix in (".ply", ".obj"):
        path = tmp_path / f"m{suffix}"
        mesh.export(path)
        cloud = load_survey(path)
        assert cloud.faces is not None and len(cloud.faces) == len(mesh.faces)
        scene = next(iter(SurveySlices(path, SurveyOptions(), LabelOptions(), FeatureOptions(), seed=0)))
        assert len(scene.mesh.faces) == len(mesh.faces)
        if suffix == ".ply":
            np.testing.assert_allclose(scene.mesh.colors[0], [200 / 255, 100 / 255, 50 / 255], atol=1e-6)


def test_point_per_cell_keeps_the_median_or_top_point() -> None:
    xyz = np.array([[0.01, 0.01, 5.0], [0.02, 0.03, 1.0], [0.05, 0.02, 3.0], [0.5, 0.5, 9.0]])
    np.testing.assert_array_equal(point_per_cell(xyz, 0.1), [2, 3])
    np.testing.assert_array_equal(point_per_cell(xyz, 0.1, "top"), [0, 3])
    with pytest.raises(ValueError):
        point_per_cell(xyz, 0.1, "mean")


def test_auto_mesh_cell_follows_point_density() -> None:
    rng = np.random.default_rng(0)
    sparse = np.column_stack([rng.uniform(0, 50, (2, 15000)).T, np.zeros(15000)])  # 6 pts/m^2
    dense = np.column_stack([rng.uniform(0, 10, (2, 40000)).T, np.zeros(40000)])  # 400 pts/m^2
    np.testing.assert_allclose(auto_mesh_cell(sparse), 1.5 / np.sqrt(6.0), rtol=0.05)
    assert auto_mesh_cell(dense) == 0.1


def test_bad_survey_paths_fail_clearly(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="no such survey"):
        load_survey(tmp_path / "missing.laz")
    bad = tmp_path / "x.xyz"
    bad.write_text("1 2 3\n")
    with pytest.raises(ValueError, match="unsupported survey format"):
        load_survey(bad)
    broken = tmp_path / "broken.las"
    broken.write_bytes(b"not a las file")
    with pytest.raises(ValueError, match="cannot read LAS"):
        load_survey(broken)


def test_chunks_tile_the_survey_with_margins() -> None:
    from tools.dataset.mesh import chunks, in_bounds

    tiles = list(chunks((0.0, 0.0, 160.1, 75.0), 80.0, 9.5))
    assert len(tiles) == 3 * 1
    pts = np.random.default_rng(0).uniform([0, 0], [160.1, 75.0], (5000, 2))
    owners = np.stack([in_bounds(pts, t.inner) for t in tiles])
    assert (owners.sum(axis=0) >= 1).all()
    for t in tiles:
        assert t.inner[2] - t.inner[0] <= 80.0 and t.outer[0] == t.inner[0] - 9.5


def test_surveyed_share_counts_occupied_square_metres() -> None:
    from tools.dataset.scene import surveyed_share

    full = np.mgrid[0:40, 0:40].reshape(2, -1).T + 0.5  # one point in every 1 m cell of 40 x 40 m
    assert surveyed_share(full, (0.0, 0.0, 40.0, 40.0)) == pytest.approx(1.0)
    corner = full[(full[:, 0] < 10) & (full[:, 1] < 10)]
    assert surveyed_share(corner, (0.0, 0.0, 40.0, 40.0)) == pytest.approx(100 / 1600)
    assert surveyed_share(full[:9], (0.0, 0.0, 40.0, 40.0)) == 0.0


def test_a_chunk_that_is_mostly_holes_is_not_rendered(tmp_path: Path) -> None:
    """A survey with one well-covered 80 m square and one holding a few dozen scattered points (a
    lake, or the edge of an orthophoto that coloured it): only the first becomes a scene, where a
    camera aimed at the second would see little but holes (it used to be kept, being >= 10 points,
    and a build over it could fail with 'could not place a camera')."""
    import trimesh

    rng = np.random.default_rng(1)
    dense = np.column_stack([rng.uniform(0, 80, (20000, 2)), rng.normal(0, 0.01, 20000)])
    sparse = np.column_stack([rng.uniform([80, 0], [160, 80], (60, 2)), np.zeros(60)])
    path = tmp_path / "two.ply"
    trimesh.PointCloud(np.vstack([dense, sparse])).export(path)
    slices = SurveySlices(path, SurveyOptions(chunk_m=80.0), LabelOptions(), FeatureOptions(), seed=0)
    assert len(slices.chunks) == 1 and slices.chunks[0].inner[2] <= 80.5
