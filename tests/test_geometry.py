"""Geometry: the spec's sanity cases, exact-ray angles (not linear FOV), round trips at 1e-9."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from payload import geometry as g

DOWN = math.radians(-90.0)
ANG = st.floats(-math.pi / 2 + 0.05, math.pi / 2 - 0.05)
YAW = st.floats(-math.pi, math.pi)


def _intr(dist=()):
    return g.make_intrinsics(640, 480, hfov_deg=80.0, distortion=dist)


def _body_ray(intr, u, v, r_bm=None):
    r_bm = g.body_from_mount_fixed(0.0, DOWN, 0.0) if r_bm is None else r_bm
    return r_bm @ g.mount_ray_for_pixel(intr, u, v)


def test_straight_down_right_of_centre_is_body_right_and_angle_x_positive():
    intr = _intr()
    r = _body_ray(intr, 400.0, 240.0)
    assert r[1] > 0 and abs(r[0]) < 1e-12 and r[2] > 0
    ax, ay = g.angles_from_ray(r)
    assert ax > 0 and abs(ay) < 1e-12


def test_straight_down_above_centre_is_body_forward_and_angle_y_negative():
    intr = _intr()
    r = _body_ray(intr, 320.0, 100.0)
    assert r[0] > 0 and abs(r[1]) < 1e-12
    ax, ay = g.angles_from_ray(r)
    assert ay < 0 and abs(ax) < 1e-12


def test_centre_pixel_straight_down_is_zero_angles():
    intr = _intr()
    ax, ay = g.angles_from_ray(_body_ray(intr, intr.cx, intr.cy))
    assert abs(ax) < 1e-12 and abs(ay) < 1e-12


def test_exact_ray_not_linear_fov_shortcut():
    intr = _intr()
    u = intr.cx + 0.5 * intr.width / 2  # half of the half-width
    ax, _ = g.angles_from_ray(_body_ray(intr, u, intr.cy))
    assert ax == pytest.approx(math.atan(0.5 * math.tan(math.radians(40.0))), abs=1e-12)
    linear = 0.5 * math.radians(40.0)
    assert abs(math.degrees(ax - linear)) > 2.0  # the spec's -2.76 deg error at HFOV 80


def test_forward_looking_camera_target_ahead_is_not_below():
    r_bm = g.body_from_mount_fixed(0.0, 0.0, 0.0)
    r = _body_ray(_intr(), 320.0, 100.0, r_bm)  # above the horizon
    with pytest.raises(ValueError):
        g.angles_from_ray(r)


def test_fov_intrinsics():
    intr = g.make_intrinsics(640, 480, hfov_deg=90.0)
    assert intr.fx == pytest.approx(320.0) and intr.fy == pytest.approx(320.0)
    assert (intr.cx, intr.cy) == (320.0, 240.0)
    with pytest.raises(ValueError):
        g.make_intrinsics(640, 480)
    with pytest.raises(ValueError):
        g.make_intrinsics(640, 480, hfov_deg=90.0, distortion=[0.1])


def test_scale_intrinsics_keeps_the_ray():
    intr = g.make_intrinsics(640, 480, fx=500, fy=510, cx=300, cy=250)
    half = g.scale_intrinsics(intr, 320, 240)
    np.testing.assert_allclose(g.pixel_to_ray(intr, 100, 50), g.pixel_to_ray(half, 50, 25), atol=1e-12)


def test_scale_intrinsics_of_a_distorted_lens_keeps_the_ray():
    """Distortion acts on normalised coordinates: the same lens at half the resolution bends the
    same ray the same way (the coefficients do not change with the image size)."""
    intr = g.make_intrinsics(640, 480, fx=500, fy=510, cx=300, cy=250, distortion=[-0.2, 0.05, 0.001, -0.001])
    half = g.scale_intrinsics(intr, 320, 240)
    np.testing.assert_allclose(g.pixel_to_ray(intr, 40, 30), g.pixel_to_ray(half, 20, 15), atol=1e-9)


def test_distortion_is_undistorted():
    dist = (-0.2, 0.05, 0.001, -0.001, 0.0)
    intr = _intr(dist)
    plain = _intr()
    ray = np.array([0.3, -0.2, 1.0])
    u, v = g.ray_to_pixel(intr, ray)
    assert (u, v) != pytest.approx(g.ray_to_pixel(plain, ray))
    np.testing.assert_allclose(g.pixel_to_ray(intr, u, v), ray, atol=1e-9)


def test_slant_distance():
    assert g.slant_distance([0, 0, 1], 10.0) == pytest.approx(10.0)
    assert g.slant_distance([1, 0, 1], 10.0) == pytest.approx(10.0 * math.sqrt(2))
    assert g.slant_distance([1, 0, -1], 10.0) == math.inf
    assert g.slant_distance([1, 0, 0], 10.0) == math.inf  # a horizontal ray never meets the ground


def test_tangents_need_a_ray_below_the_vehicle():
    assert g.tangents_from_ray([0.2, -0.1, 2.0]) == pytest.approx((-0.05, -0.1))
    for r in ([0.1, 0.2, 0.0], [0.1, 0.2, -1.0]):  # horizontal, upward: no tangent exists
        with pytest.raises(ValueError, match=r"^ray does not point below the vehicle \(z <= 0\)$"):
            g.tangents_from_ray(r)


def test_gimbal_stabilised_equals_fixed_when_vehicle_level():
    fixed = g.body_from_mount_fixed(0.1, -1.2, 0.3)
    gim = g.body_from_mount_gimbal(0.1, -1.2, 0.3, 0.0, 0.0, 0.7)
    np.testing.assert_allclose(fixed, gim, atol=1e-12)


def test_gimbal_straight_down_vehicle_tilted_still_looks_down_in_ned():
    # horizon-referenced gimbal at -90 deg: the centre ray is earth-down whatever the vehicle does
    r_bm = g.body_from_mount_gimbal(0.0, DOWN, 0.0, 0.2, -0.1, 1.0)
    r_b = r_bm @ g.mount_ray_for_pixel(_intr(), 320.0, 240.0)
    np.testing.assert_allclose(g.unit(g.body_to_ned(r_b, 0.2, -0.1, 1.0)), [0, 0, 1], atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(u=st.floats(0, 639), v=st.floats(0, 479))
def test_pixel_ray_round_trip(u, v):
    intr = _intr()
    uu, vv = g.pixel_for_mount_ray(intr, g.mount_ray_for_pixel(intr, u, v))
    assert abs(uu - u) < 1e-9 and abs(vv - v) < 1e-9


@settings(max_examples=100, deadline=None)
@given(u=st.floats(40, 600), v=st.floats(40, 440))
def test_distorted_pixel_ray_round_trip(u, v):
    intr = _intr((-0.1, 0.02, 0.0005, -0.0005, 0.0))
    uu, vv = g.ray_to_pixel(intr, g.pixel_to_ray(intr, u, v))
    assert abs(uu - u) < 1e-9 and abs(vv - v) < 1e-9


@settings(max_examples=200, deadline=None)
@given(roll=ANG, pitch=ANG, yaw=YAW)
def test_rpy_round_trip(roll, pitch, yaw):
    r = g.rotation_rpy(roll, pitch, yaw)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    back = g.rpy_from_rotation(r)
    np.testing.assert_allclose(g.rotation_rpy(*back), r, atol=1e-9)
    assert abs(back[0] - roll) < 1e-9 and abs(back[1] - pitch) < 1e-9
    assert abs(math.remainder(back[2] - yaw, 2 * math.pi)) < 1e-9


@settings(max_examples=200, deadline=None)
@given(roll=ANG, pitch=ANG, yaw=YAW)
def test_quaternion_round_trip(roll, pitch, yaw):
    r = g.rotation_rpy(roll, pitch, yaw)
    q = g.rotation_to_quaternion(r)
    np.testing.assert_allclose(g.quaternion_to_rotation(q), r, atol=1e-9)


def test_quaternion_known_values():
    np.testing.assert_allclose(g.quaternion_to_rotation((1, 0, 0, 0)), np.eye(3))
    c = math.cos(math.pi / 4)
    np.testing.assert_allclose(g.quaternion_to_rotation((c, 0, -c, 0)), g.rot_y(-math.pi / 2), atol=1e-12)
    with pytest.raises(ValueError):
        g.quaternion_to_rotation((0, 0, 0, 0))


@settings(max_examples=300, deadline=None)
@given(
    u=st.floats(0, 639),
    v=st.floats(0, 479),
    g_roll=st.floats(-0.3, 0.3),
    g_pitch=st.floats(-1.57, -1.0),
    g_yaw=st.floats(-0.5, 0.5),
    roll=st.floats(-0.4, 0.4),
    pitch=st.floats(-0.4, 0.4),
    yaw=YAW,
)
def test_pixel_to_angles_round_trip_through_body_and_frames(u, v, g_roll, g_pitch, g_yaw, roll, pitch, yaw):
    intr = _intr()
    r_m = g.mount_ray_for_pixel(intr, u, v)
    r_bm = g.body_from_mount_gimbal(g_roll, g_pitch, g_yaw, roll, pitch, yaw)
    r_b = r_bm @ r_m
    if r_b[2] <= 0.05:
        return
    ax, ay = g.angles_from_ray(r_b)
    los = g.ray_from_angles(ax, ay)
    np.testing.assert_allclose(g.unit(los), g.unit(r_b), atol=1e-9)  # exactly the autopilot's LOS
    tx, ty = g.tangents_from_ray(r_b)
    np.testing.assert_allclose(g.unit(g.ray_from_tangents(tx, ty)), g.unit(r_b), atol=1e-9)
    # and back to the pixel
    r_m_back = r_bm.T @ los
    uu, vv = g.pixel_for_mount_ray(intr, r_m_back)
    assert abs(uu - u) < 1e-9 and abs(vv - v) < 1e-9
    # body <-> local FRD <-> NED
    r_l = g.body_to_local_frd(r_b, roll, pitch)
    np.testing.assert_allclose(g.local_frd_to_body(r_l, roll, pitch), r_b, atol=1e-9)
    np.testing.assert_allclose(g.rot_z(yaw) @ r_l, g.body_to_ned(r_b, roll, pitch, yaw), atol=1e-9)
    np.testing.assert_allclose(
        g.ned_to_body(g.body_to_ned(r_b, roll, pitch, yaw), roll, pitch, yaw), r_b, atol=1e-9
    )
    # LOCAL_FRD straight from the gimbal agrees with levelling the body ray
    np.testing.assert_allclose(g.local_frd_from_gimbal(g_roll, g_pitch, g_yaw) @ r_m, r_l, atol=1e-9)


# --- the edges of every input (from mutation testing: each check must refuse exactly what it says) ---


def test_field_of_view_must_lie_strictly_between_0_and_180_deg():
    assert g.focal_from_fov(100, 0.5) == pytest.approx(50 / math.tan(math.radians(0.25)))
    assert g.focal_from_fov(100, 179.5) == pytest.approx(50 / math.tan(math.radians(89.75)))
    for fov in (0.0, -10.0, 180.0, 180.5):
        with pytest.raises(ValueError, match=rf"^field of view {fov} deg must be in \(0, 180\)$"):
            g.focal_from_fov(100, fov)


def test_intrinsics_need_a_positive_size_in_each_dimension():
    one = g.make_intrinsics(1, 1, fx=1.0)  # the smallest image
    assert (one.width, one.height, one.cx, one.cy) == (1, 1, 0.5, 0.5)
    for w, h in ((0, 10), (10, 0), (-1, 10), (10, -1), (0, 0)):
        with pytest.raises(ValueError, match=rf"^image size {w}x{h} must be positive$"):
            g.make_intrinsics(w, h, fx=100.0)


def test_any_positive_focal_length_centre_or_field_of_view_is_used_as_given():
    intr = g.make_intrinsics(640, 480, fx=2.0, fy=1.0, cx=1.0, cy=1.0)  # 0 means "not given", 1 is a value
    assert (intr.fx, intr.fy, intr.cx, intr.cy) == (2.0, 1.0, 1.0, 1.0)
    intr = g.make_intrinsics(640, 480, hfov_deg=1.0)
    assert intr.fx == pytest.approx(g.focal_from_fov(640, 1.0)) and intr.fy == intr.fx  # square pixels
    intr = g.make_intrinsics(640, 480, hfov_deg=60.0, vfov_deg=1.0)
    assert intr.fy == pytest.approx(g.focal_from_fov(480, 1.0))  # a vertical FOV sets fy from the height
    intr = g.make_intrinsics(640, 480, hfov_deg=60.0, vfov_deg=50.0)
    assert intr.fy == pytest.approx(240 / math.tan(math.radians(25.0)))
    with pytest.raises(ValueError, match=r"^need fx or hfov_deg$"):
        g.make_intrinsics(640, 480, hfov_deg=0.0)


def test_distortion_takes_the_opencv_coefficient_counts_only():
    for n in (0, 4, 5, 8, 12, 14):
        assert len(g.make_intrinsics(64, 48, fx=50.0, distortion=[0.0] * n).distortion) == n
    for n in (1, 3, 6, 9, 13, 15):
        with pytest.raises(ValueError, match=rf"^distortion needs 4, 5, 8, 12 or 14 coefficients, got {n}$"):
            g.make_intrinsics(64, 48, fx=50.0, distortion=[0.0] * n)


def test_integer_pixels_and_rays_work_through_a_distorted_lens():
    """Callers pass ints (a pixel index, the axis (0, 0, 1)); OpenCV only takes floating point."""
    intr = g.make_intrinsics(640, 480, fx=500, fy=500, cx=320, cy=240, distortion=[-0.2, 0.05, 0.001, -0.001])
    np.testing.assert_allclose(g.pixel_to_ray(intr, 320, 240), [0.0, 0.0, 1.0], atol=1e-12)
    assert g.ray_to_pixel(intr, [0, 0, 1]) == pytest.approx((320.0, 240.0))
    u, v = g.ray_to_pixel(intr, [1, 1, 4])
    np.testing.assert_allclose(g.pixel_to_ray(intr, u, v), [0.25, 0.25, 1.0], atol=1e-9)


@pytest.mark.parametrize("z", [0.0, -1.0])
def test_rays_that_do_not_reach_the_image_or_the_ground_are_refused(z):
    intr = g.make_intrinsics(640, 480, fx=500.0)
    with pytest.raises(ValueError, match=r"^ray points away from the image plane \(z <= 0\)$"):
        g.ray_to_pixel(intr, [0.1, 0.1, z])
    with pytest.raises(ValueError, match=r"^ray does not point below the vehicle \(z <= 0\)$"):
        g.angles_from_ray([0.1, 0.1, z])


def test_a_zero_vector_has_no_direction():
    assert g.unit([0, 3, 4]).tolist() == [0.0, 0.6, 0.8]
    with pytest.raises(ValueError, match=r"^zero vector has no direction$"):
        g.unit([0.0, 0.0, 0.0])


def test_a_quaternion_of_zero_or_non_finite_length_is_refused_by_name():
    for q in ((0.0, 0.0, 0.0, 0.0), (math.nan, 0.0, 0.0, 1.0), (math.inf, 0.0, 0.0, 0.0)):
        with pytest.raises(ValueError, match=r"^quaternion \(.*\) is not a rotation$"):
            g.quaternion_to_rotation(q)


@pytest.mark.parametrize("pitch", [-math.pi / 2, math.pi / 2])
@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.5])
def test_a_gimbal_straight_down_or_up_from_a_quaternion_puts_roll_into_yaw(pitch, yaw):
    """At pitch +-90 deg roll and yaw turn about one axis: rpy_from_rotation reports roll 0 and the
    whole turn as yaw, and never fails on the rounding of a quaternion's matrix (|r20| a hair above 1)."""
    from tests.oracles.geometry import gimbal_quaternion_wxyz

    r = g.quaternion_to_rotation(gimbal_quaternion_wxyz(0.0, pitch, yaw))
    roll, p, y = g.rpy_from_rotation(r)
    assert roll == 0.0 and p == pytest.approx(pitch, abs=1e-7)
    np.testing.assert_allclose(g.rotation_rpy(roll, p, y), r, atol=1e-7)
    for r2 in (r, r * (1 + 4e-16)):  # |r20| rounded above 1 in either direction
        assert math.isfinite(g.rpy_from_rotation(r2)[1])
