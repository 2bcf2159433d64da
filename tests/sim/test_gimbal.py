"""The gimbal variant's pure parts: the camera rotation from a reported gimbal attitude, the flags and
pitch read from GIMBAL_DEVICE_ATTITUDE_STATUS, and the report's gimbal statistics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from payload import geometry as g
from tools.sim.camera import CameraModel, Pose, ground_point, homography, render
from tools.sim.gimbal import gimbal_pose_fn, gimbal_stats
from tools.sim.scene import bright_pad_scene
from tools.sim.vehicle import GimbalSample, gimbal_pitch_deg, gimbal_yaw_is_earth

CAM = CameraModel(width=320, height=240, hfov_deg=65.0, noise_sigma=0.0)


def quat(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """(w, x, y, z) of Rz(yaw) Ry(pitch) Rx(roll), written out (the ZYX Euler formula)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


NADIR = quat(0.0, math.radians(-90.0), 0.0)


@pytest.fixture(scope="module")
def scene():
    return bright_pad_scene(0, size_m=40.0, res_m=0.05, pad_centre_ne=(6.0, 4.0), pad_side_m=6.0)


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.0])
def test_gimbal_down_on_a_level_vehicle_is_the_fixed_nadir_mount(scene, yaw):
    fixed = Pose(1.0, -2.0, -12.0, 0.0, 0.0, yaw)
    gimbal = Pose(1.0, -2.0, -12.0, 0.0, 0.0, yaw, gimbal_q=NADIR)
    assert homography(scene, gimbal, CAM) == pytest.approx(homography(scene, fixed, CAM), abs=1e-9)
    img_f, safe_f = render(scene, fixed, CAM)
    img_g, safe_g = render(scene, gimbal, CAM)
    assert np.array_equal(img_f, img_g) and np.array_equal(safe_f, safe_g)


@pytest.mark.parametrize("roll,pitch", [(0.0, math.radians(10.0)), (math.radians(-8.0), math.radians(-6.0))])
def test_stabilised_gimbal_on_a_tilted_vehicle_still_sees_nadir(scene, roll, pitch):
    """The image centre is the point straight below; the view is the level vehicle's. A fixed mount
    on the same tilted vehicle does not see nadir (so the check can fail)."""
    level = Pose(0.0, 0.0, -10.0, 0.0, 0.0, 0.4, gimbal_q=NADIR)
    tilted = Pose(0.0, 0.0, -10.0, roll, pitch, 0.4, gimbal_q=NADIR)
    assert ground_point(tilted, CAM, CAM.width / 2, CAM.height / 2) == pytest.approx((0.0, 0.0), abs=1e-9)
    assert homography(scene, tilted, CAM) == pytest.approx(homography(scene, level, CAM), abs=1e-9)
    fixed = Pose(0.0, 0.0, -10.0, roll, pitch, 0.4)
    off = np.hypot(*ground_point(fixed, CAM, CAM.width / 2, CAM.height / 2))
    assert off > 10.0 * math.tan(math.radians(5.0))


def test_unknown_gimbal_frame_is_refused():
    with pytest.raises(ValueError, match="gimbal frame"):
        ground_point(Pose(0.0, 0.0, -10.0, 0.0, 0.0, 0.0, gimbal_q=NADIR, gimbal_frame="body"), CAM, 1.0, 1.0)


def test_gimbal_yaw_follows_the_vehicle_unless_earth_referenced(scene):
    """Yaw relative to the vehicle: a vehicle yawed east with the gimbal down sees north on the left
    (as the fixed mount does); an earth-referenced yaw 0 keeps north up whatever the vehicle's yaw."""
    east = math.pi / 2
    _, safe = render(scene, Pose(0.0, 0.0, -10.0, 0.0, 0.0, east, gimbal_q=NADIR), CAM)
    vs, us = np.nonzero(safe)
    assert us.mean() < CAM.width / 2 and vs.mean() < CAM.height / 2  # pad (north-east): left, ahead
    earth = Pose(0.0, 0.0, -10.0, 0.0, 0.0, east, gimbal_q=NADIR, gimbal_frame="earth")
    north_up = Pose(0.0, 0.0, -10.0, 0.0, 0.0, 0.0, gimbal_q=NADIR)
    assert homography(scene, earth, CAM) == pytest.approx(homography(scene, north_up, CAM), abs=1e-9)


def test_tilted_gimbal_looks_ahead_by_the_tilt():
    """Pitch -70 on a level vehicle yawed 0: the image centre lies h * tan(20 deg) north of the vehicle."""
    pose = Pose(0.0, 0.0, -10.0, 0.0, 0.0, 0.0, gimbal_q=quat(0.0, math.radians(-70.0), 0.0))
    n, e = ground_point(pose, CAM, CAM.width / 2, CAM.height / 2)
    assert (n, e) == pytest.approx((10.0 * math.tan(math.radians(20.0)), 0.0), abs=1e-9)


angle = st.floats(-0.3, 0.3)


@settings(max_examples=40, deadline=None)
@given(
    g_roll=angle,
    g_pitch=st.floats(math.radians(-110.0), math.radians(-50.0)),
    g_yaw=angle,
    v_roll=angle,
    v_pitch=angle,
    v_yaw=st.floats(-math.pi, math.pi),
)
def test_gimbal_camera_rays_are_payload_geometry(g_roll, g_pitch, g_yaw, v_roll, v_pitch, v_yaw):
    """The simulator's gimbal camera (from the quaternion, no Euler angles) is payload's
    `body_from_mount_gimbal` (from Euler angles): every pixel meets the ground at the same point."""
    pose = Pose(2.0, -1.0, -15.0, v_roll, v_pitch, v_yaw, gimbal_q=quat(g_roll, g_pitch, g_yaw))
    intr = g.make_intrinsics(CAM.width, CAM.height, hfov_deg=CAM.hfov_deg)
    r_nb = g.rotation_rpy(v_roll, v_pitch, v_yaw)
    r_bm = g.body_from_mount_gimbal(g_roll, g_pitch, g_yaw, v_roll, v_pitch, v_yaw)
    for u, v in ((10.0, 20.0), (160.0, 120.0), (300.0, 200.0)):
        ray_n = r_nb @ r_bm @ g.optical_to_mount(g.pixel_to_ray(intr, u, v))
        got = ground_point(pose, CAM, u, v)
        if ray_n[2] <= 1e-6:
            assert got is None
            continue
        t = -pose.down / ray_n[2]
        assert got == pytest.approx((pose.north + t * ray_n[0], pose.east + t * ray_n[1]), abs=1e-6)


@pytest.mark.parametrize(
    "flags,earth",
    [
        (
            4 | 8 | 32,
            False,
        ),  # what ArduPilot's servo mount sends: ROLL_LOCK | PITCH_LOCK | YAW_IN_VEHICLE_FRAME
        (4 | 8 | 16 | 64, True),  # yaw locked, in the earth frame
        (4 | 8 | 16, True),  # older gimbals: YAW_LOCK alone means earth-referenced
        (4 | 8, False),
    ],
)
def test_gimbal_yaw_frame_from_the_mavlink_flags(flags, earth):
    assert gimbal_yaw_is_earth(flags) is earth


def test_gimbal_pitch_and_stats():
    assert gimbal_pitch_deg(NADIR) == pytest.approx(-90.0, abs=1e-6)
    assert gimbal_pitch_deg(quat(0.2, math.radians(-70.0), 1.0)) == pytest.approx(-70.0, abs=1e-9)
    # the quaternion ArduPilot SITL reported after being told pitch -90 (not normalised exactly)
    assert gimbal_pitch_deg((0.7071071863, -8.07e-05, -0.7071063518, -8.07e-05)) == pytest.approx(
        -90.0, abs=0.05
    )
    samples = [
        GimbalSample(10.0 + 0.04 * i, quat(0.0, math.radians(-90.0 + (i == 3)), 0.0), "horizon")
        for i in range(26)
    ]
    s = gimbal_stats(samples, 10.0, 11.0)
    assert s["count"] == 26 and s["rate_hz"] == pytest.approx(25.0) and s["max_gap_s"] == pytest.approx(0.04)
    assert s["pitch_deg_min"] == pytest.approx(-90.0, abs=0.01) and s["pitch_deg_max"] == pytest.approx(-89.0)
    assert s["frames"] == ["horizon"] and gimbal_stats(samples, 20.0)["count"] == 0


def test_no_gimbal_frame_before_the_gimbal_reports():
    poses = iter(
        [None, Pose(0.0, 0.0, -5.0, 0.0, 0.0, 0.0), Pose(0.0, 0.0, -5.0, 0.0, 0.0, 0.0, gimbal_q=NADIR)]
    )
    fn = gimbal_pose_fn(lambda: next(poses))
    assert fn() is None and fn() is None and fn().gimbal_q == NADIR
