"""Camera simulator geometry against independent expectations, and the scene look-ups."""

from __future__ import annotations

import math

import numpy as np
import pytest

from payload import geometry as g
from tools.sim.camera import CameraModel, Pose, ground_point, homography, render
from tools.sim.scene import bright_pad_scene

CAM = CameraModel(width=320, height=240, hfov_deg=65.0, noise_sigma=0.0)


@pytest.fixture(scope="module")
def scene():
    return bright_pad_scene(0, size_m=40.0, res_m=0.05, pad_centre_ne=(6.0, 4.0), pad_side_m=6.0)


def test_scene_lookup_and_clearance(scene):
    assert scene.lookup(6.0, 4.0) == (True, pytest.approx(3.0, abs=0.1))  # pad centre, 3 m to its edge
    assert scene.lookup(0.0, 0.0)[0] is False and scene.lookup(0.0, 0.0)[1] == 0.0
    assert scene.lookup(6.0, 6.5) == (True, pytest.approx(0.5, abs=0.1))
    assert scene.lookup(500.0, 0.0) == (False, 0.0)


def test_nadir_view_is_upright_north_up_east_right(scene):
    """Yaw 0 over home at 20 m: the pad (north-east) is above and right of the image centre."""
    img, safe = render(scene, Pose(0.0, 0.0, -20.0, 0.0, 0.0, 0.0), CAM)
    vs, us = np.nonzero(safe)
    assert us.mean() > CAM.width / 2 and vs.mean() < CAM.height / 2
    f = CAM.k[0, 0]
    assert us.mean() == pytest.approx(CAM.width / 2 + f * 4.0 / 20.0, abs=2.0)
    assert vs.mean() == pytest.approx(CAM.height / 2 - f * 6.0 / 20.0, abs=2.0)
    assert img[safe].mean() > 150 and img[~safe].mean() < 100  # the pad is bright, the ground dark
    assert img[~safe].std() > 5  # textured, not flat colour


def test_yaw_east_puts_north_on_the_left(scene):
    _, safe = render(scene, Pose(0.0, 0.0, -10.0, 0.0, 0.0, math.pi / 2), CAM)
    vs, us = np.nonzero(safe)
    assert us.mean() < CAM.width / 2 and vs.mean() < CAM.height / 2  # pad: north (left), east (ahead)


@pytest.mark.parametrize(
    "pose",
    [
        Pose(1.0, -2.0, -12.0, 0.1, -0.05, 0.7),
        Pose(-3.0, 5.0, -8.0, -0.2, 0.15, -2.0),
    ],
)
def test_pixel_ray_matches_payload_geometry(pose):
    """The simulator's camera is payload's default mount: the same pixel gives the same ground point."""
    intr = g.make_intrinsics(CAM.width, CAM.height, hfov_deg=CAM.hfov_deg)
    r_bm = g.body_from_mount_fixed(0.0, math.radians(-90.0), 0.0)
    r_nb = g.rotation_rpy(pose.roll, pose.pitch, pose.yaw)
    for u, v in ((10.0, 20.0), (160.0, 120.0), (300.0, 200.0)):
        ray_n = r_nb @ r_bm @ g.optical_to_mount(g.pixel_to_ray(intr, u, v))
        t = -pose.down / ray_n[2]
        expect = (pose.north + t * ray_n[0], pose.east + t * ray_n[1])
        assert ground_point(pose, CAM, u, v) == pytest.approx(expect, abs=1e-9)


def test_homography_maps_ground_points_to_their_pixels(scene):
    pose = Pose(1.0, -2.0, -12.0, 0.1, -0.05, 0.7)
    h = homography(scene, pose, CAM)
    for u, v in ((10.0, 20.0), (300.0, 200.0)):
        n, e = ground_point(pose, CAM, u, v)
        col, row = scene.to_pixel(np.array(n), np.array(e))
        p = h @ np.array([col, row, 1.0])
        assert p[:2] / p[2] == pytest.approx([u, v], abs=1e-6)


def test_committed_known_model_is_the_builders_output(tmp_path):
    from known_model import FIXTURE, write_bright_is_safe_model

    fresh = write_bright_is_safe_model(tmp_path)
    assert FIXTURE.read_bytes() == fresh.read_bytes()
    assert FIXTURE.with_suffix(".json").read_text() == fresh.with_suffix(".json").read_text()


def test_known_model_output_is_the_logistic_of_the_pixel():
    """LiteRT on the committed model: P(safe) = sigmoid(0.05 (pixel - 128)) within one output step."""
    from ai_edge_litert.interpreter import Interpreter
    from known_model import FIXTURE, SIDE, SLOPE

    it = Interpreter(model_path=str(FIXTURE))
    it.allocate_tensors()
    x = (np.arange(SIDE * SIDE) % 256).astype(np.uint8).reshape(1, SIDE, SIDE, 1)
    it.set_tensor(it.get_input_details()[0]["index"], x)
    it.invoke()
    p = it.get_tensor(it.get_output_details()[0]["index"]).astype(float) / 256.0
    expect = 1.0 / (1.0 + np.exp(-SLOPE * (x.astype(float) - 128.0)))
    assert np.abs(p - expect).max() <= 1.5 / 256


@pytest.mark.shared("data/real/deepforest/2019_BLAN_3_751000_4330000_image_crop.jpg")
def test_ortho_scene_keeps_the_label_files_classes_and_resolution():
    """`--scene ortho:LABELS.json`: the pasture labels' bush is unsafe, open pasture safe, 0.1 m a cell,
    home at the image centre (image pixel (x, y) is at north = (512 - y) * 0.1, east = (x - 512) * 0.1)."""
    from pathlib import Path

    from tools.sim.scene import ortho

    labels = Path(__file__).resolve().parents[2] / "tools/realdata/labels/df-blan-pasture.json"
    sc = ortho(labels)
    assert sc.name == "ortho:df-blan-pasture" and sc.res_m == 0.1 and sc.safe.shape == (1024, 1024)

    def at(x: float, y: float) -> tuple[bool, float]:
        return sc.lookup((512 - y) * 0.1, (x - 512) * 0.1)

    assert at(455, 468)[0] is False  # the labeller's "isolated reddish bush" site
    safe, clearance = at(300, 300)  # open pasture, the labeller's "pasture-nw" site
    assert safe and clearance > 5.0
    assert 0.7 < sc.safe.mean() < 0.95  # mostly pasture, the bushes and their margins unsafe


def test_ortho_scene_with_a_bad_label_file_is_a_value_error(tmp_path):
    from tools.sim.scene import ortho

    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match=r"bad\.json"):
        ortho(bad)
