"""Rendering against geometry: pinhole projection, pixel alignment of image and mask, edges."""

from __future__ import annotations

import numpy as np
import pytest

from tools.dataset.camera import Camera, CameraOptions, camera_from_target, intrinsics, look_at
from tools.dataset.labels import label_mesh
from tools.dataset.mesh import NO_MATERIAL, SurfaceMesh, grid_faces
from tools.dataset.render import Lighting, Renderer

FLAT_LIGHT = Lighting(sun_elevation_deg=90.0, ambient=1.0, shadows=False)


def plane(size: float = 40.0, spacing: float = 0.5, colors=None, safety=None) -> SurfaceMesh:
    """A flat z = 0 grid centred on the origin with per-vertex colors/safety from functions of x, y."""
    n = round(size / spacing) + 1
    axis = np.linspace(-size / 2, size / 2, n)
    x, y = np.meshgrid(axis, axis)
    verts = np.column_stack([x.ravel(), y.ravel(), np.zeros(n * n)])
    col = colors(verts) if colors else np.full((n * n, 3), 0.5)
    mesh = SurfaceMesh(verts, grid_faces(n, n), col, np.full(n * n, NO_MATERIAL), np.zeros(n * n, bool))
    mesh.safety = (safety(verts) if safety else np.ones(n * n)).astype(np.float32)
    return mesh


def spot(centre: tuple[float, float], radius: float = 0.6):
    def colors(v: np.ndarray) -> np.ndarray:
        inside = np.hypot(v[:, 0] - centre[0], v[:, 1] - centre[1]) <= radius
        return np.where(inside[:, None], 1.0, 0.1) * np.ones((1, 3))

    return colors


@pytest.mark.parametrize(
    ("position", "roll", "point"),
    [
        ((0.0, 0.0, 20.0), 0.0, (3.0, 2.0)),
        ((-8.0, 5.0, 15.0), 0.7, (2.0, -3.0)),
        ((6.0, -6.0, 12.0), 2.0, (0.0, 0.0)),
    ],
)
def test_known_point_projects_where_the_pinhole_model_says(position, roll, point) -> None:
    """A bright spot on the plane renders at u = fx X/Z + cx, v = fy Y/Z + cy (within a pixel)."""
    renderer = Renderer(plane(spacing=0.1, colors=spot(point)))
    fx, fy, cx, cy = intrinsics(320, 240, 60.0)
    pos = np.array(position)
    cam = Camera(320, 240, fx, fy, cx, cy, pos, look_at(pos, np.array([0.0, 0.0, 0.0]), roll))
    view = renderer.render(cam, FLAT_LIGHT)
    bright = (view.gray() > 0.5) & view.hit  # the sky is bright too
    vs, us = np.nonzero(bright)
    # Independent pinhole arithmetic in the camera frame.
    p_cam = cam.rotation.T @ (np.array([point[0], point[1], 0.0]) - pos)
    expected = np.array([fx * p_cam[0] / p_cam[2] + cx, fy * p_cam[1] / p_cam[2] + cy])
    assert len(us) > 10
    np.testing.assert_allclose([us.mean(), vs.mean()], expected, atol=1.0)
    np.testing.assert_allclose(cam.project(np.array([[point[0], point[1], 0.0]]))[0][0], expected, atol=1e-9)


def test_nadir_camera_footprint_matches_field_of_view() -> None:
    """Looking straight down from h, the image spans 2 h tan(hfov/2) metres."""
    renderer = Renderer(plane(size=80.0))
    cam = camera_from_target(
        np.zeros(3), 10.0, 0.0, 0.0, 0.0, CameraOptions(width=200, height=200, hfov_deg=90)
    )
    view = renderer.render(cam, FLAT_LIGHT)
    np.testing.assert_allclose(view.depth[100, 0] * np.cos(np.radians(45 * 199 / 200)), 10.0, rtol=2e-3)
    ray = cam.pixel_rays().reshape(200, 200, 3)
    hit_left = cam.position + ray[100, 0] * view.depth[100, 0]
    np.testing.assert_allclose(np.abs(hit_left[:2]).max(), 10.0 * 99.5 / 100, rtol=1e-3)


def test_image_and_mask_are_pixel_aligned() -> None:
    """Paint exactly the unsafe vertices dark: the dark pixels and the black mask pixels coincide."""

    def unsafe(v: np.ndarray) -> np.ndarray:
        return (np.hypot(v[:, 0] - 2.0, v[:, 1] + 1.0) < 4.0) | (v[:, 0] > 9.0)

    mesh = plane(
        spacing=0.25,
        colors=lambda v: np.where(unsafe(v)[:, None], 0.0, 1.0) * np.ones((1, 3)),
        safety=lambda v: np.where(unsafe(v), 0.0, 1.0),
    )
    renderer = Renderer(mesh)
    cam = camera_from_target(
        np.zeros(3), 18.0, np.radians(30), 1.0, 0.4, CameraOptions(width=256, height=256)
    )
    view = renderer.render(cam, FLAT_LIGHT)
    mask = view.mask()
    dark = view.gray() < 0.5
    assert 0.1 < dark.mean() < 0.9
    np.testing.assert_array_equal(dark & view.hit, (mask == 0) & view.hit)


def test_terrain_edge_and_outside_are_unsafe(rng: np.random.Generator) -> None:
    """Labelled by the real pipeline, a flat plane is safe inside, unsafe near its edge and beyond."""
    mesh = plane(size=30.0, spacing=0.25)
    label_mesh(mesh, rng)
    renderer = Renderer(mesh)
    # Camera over the +x edge, looking at it: part of the view is past the terrain.
    cam = camera_from_target(
        np.array([15.0, 0.0, 0.0]), 20.0, 0.0, 0.0, 0.0, CameraOptions(width=200, height=200)
    )
    view = renderer.render(cam, FLAT_LIGHT)
    mask = view.mask()
    assert not view.hit.all() and view.hit.any()
    assert (mask[~view.hit] == 0).all()
    xy = np.array([[0.0, 0.0], [10.0, 0.0], [14.9, 0.0], [0.0, -14.9]])
    _, safety = renderer.surface_at(xy)
    assert safety[0] > 0.99 and safety[1] > 0.5
    assert safety[2] < 0.5 and safety[3] < 0.5


def test_shadows_darken_the_ground_behind_a_box() -> None:
    from tools.dataset.mesh import box_mesh, merge

    ground = plane(size=30.0)
    bv, bf = box_mesh(np.zeros(3), np.array([2.0, 2.0, 6.0]))
    box = SurfaceMesh(bv, bf, np.full((8, 3), 0.5), np.full(8, NO_MATERIAL), np.zeros(8, bool))
    mesh = merge([ground, box])
    mesh.safety = np.ones(len(mesh.vertices), np.float32)
    renderer = Renderer(mesh)
    cam = camera_from_target(np.zeros(3), 30.0, 0.0, 0.0, 0.0, CameraOptions(width=200, height=200))
    sun_east = Lighting(sun_elevation_deg=45.0, sun_azimuth_deg=0.0, ambient=0.3, shadows=True)
    view = renderer.render(cam, sun_east)
    west, east = cam.project(np.array([[-4.0, 0.0, 0.0], [4.0, 0.0, 0.0]]))[0].round().astype(int)
    gray = view.gray()
    assert gray[west[1], west[0]] < 0.7 * gray[east[1], east[0]]


def test_sun_glints_sparkle_on_water_only() -> None:
    """Glints add light to water pixels alone, more of them the larger the amount; none at 0."""
    from tools.dataset.terrain import MATERIAL_IDS

    mesh = plane()
    half = mesh.vertices[:, 0] < 0  # west half water, east half grass
    mesh.material = np.where(half, MATERIAL_IDS["river"], MATERIAL_IDS["grass"]).astype(mesh.material.dtype)
    renderer = Renderer(mesh)
    cam = Camera(200, 200, *intrinsics(200, 200, 60.0), position=np.array([0.0, 0.0, 8.0]),
                 rotation=look_at(np.array([0.0, 0.0, 8.0]), np.zeros(3)))  # fmt: skip
    dry = renderer.render(cam, FLAT_LIGHT).gray()
    some = renderer.render(cam, Lighting(90.0, ambient=1.0, shadows=False, glints=0.3)).gray()
    many = renderer.render(cam, Lighting(90.0, ambient=1.0, shadows=False, glints=1.0)).gray()
    world_x = cam.pixel_rays()[:, 0].reshape(200, 200)  # nadir camera: ray x has the sign of ground x
    water, land = world_x < -0.05, world_x > 0.05
    np.testing.assert_array_equal(some[land], dry[land])
    np.testing.assert_array_equal(many[land], dry[land])
    assert (some >= dry - 1e-6).all()
    lit_some, lit_many = (some - dry > 0.1)[water].mean(), (many - dry > 0.1)[water].mean()
    assert 0.0 < lit_some < lit_many < 0.5


def test_a_view_that_never_sees_enough_surface_keeps_the_best_draw(small_scene) -> None:
    """With an unreachable --min-hit-fraction every draw is short: the pair is the draw that saw the
    most surface (not merely the last), and its record says how much that was."""
    from tools.dataset.augment import sample_lighting
    from tools.dataset.camera import CameraOptions
    from tools.dataset.dataset import VIEW_TRIES, BuildOptions, render_pair, sample_camera
    from tools.dataset.render import Renderer

    cam_opts = CameraOptions(
        width=48, height=48, min_height_m=30.0, max_height_m=60.0, max_deflection_deg=45.0
    )
    opts = BuildOptions(camera=cam_opts, min_hit_fraction=1.01, augment=False)
    renderer = Renderer(small_scene.mesh, texture_seed=0)
    replay = np.random.default_rng(7)
    hits = []
    for _ in range(VIEW_TRIES):
        cam, _ = sample_camera(renderer, small_scene, replay, cam_opts)
        light = sample_lighting(replay, opts.photometric)
        hits.append(float(renderer.render(cam, light).hit.mean()))
    assert hits[-1] < max(hits)  # the last draw is not the best one, so the two can be told apart
    _, _, record = render_pair(renderer, small_scene, np.random.default_rng(7), opts)
    assert record["hit_fraction"] == pytest.approx(max(hits))
