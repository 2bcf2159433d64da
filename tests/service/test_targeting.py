"""LANDING_TARGET geometry against an independent oracle, and the staleness windows at their edges.

Expected angles come from `tests.oracles.geometry` (closed-form pinhole + scipy rotations, never
`payload.geometry`); telemetry goes in as real MAVLink messages through `Telemetry.update`.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mav

from payload.config import CameraConfig, LimitsConfig, MavlinkConfig
from payload.mavlink.telemetry import Telemetry
from payload.service.targeting import (
    ATTITUDE_MATCH_NS,
    TELEMETRY_MAX_AGE_NS,
    camera_pose,
    ground_homography,
    ground_point,
    intrinsics_for,
    nadir_pixel,
    pixel_of_ground_point,
    solve_target,
)
from tests.oracles import geometry as oracle

W, H, HFOV = 320, 240, 60.0
FX = (W / 2) / math.tan(math.radians(HFOV) / 2)  # the spec's fx = (W/2)/tan(HFOV/2), square pixels
CX, CY = W / 2, H / 2
CAPTURE = 50_000_000_000
HEIGHT = 12.0
YAW_IN_VEHICLE_FRAME = mav.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME  # MAVLink 32
YAW_IN_EARTH_FRAME = mav.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME  # MAVLink 64
EXACT = 1e-9
# the geometry tests look at the geometry, not at the plausibility bounds ([limits], tested in
# test_service_bounds.py): rays far off nadir and steep tilts are allowed here
WIDE = LimitsConfig(max_tilt_deg=89.0, max_off_nadir_deg=179.0, max_off_axis_deg=89.0, max_distance_m=1e9)
GIMBAL_MATCH_NS = int(LimitsConfig().gimbal_match_ms * 1e6)


def attitude_msg(roll, pitch, yaw):
    return mav.MAVLink_attitude_message(0, roll, pitch, yaw, 0.0, 0.0, 0.0)


def gimbal_msg(roll, pitch, yaw, earth):
    q = oracle.gimbal_quaternion_wxyz(roll, pitch, yaw)
    flags = YAW_IN_EARTH_FRAME if earth else YAW_IN_VEHICLE_FRAME
    return mav.MAVLink_gimbal_device_attitude_status_message(0, 0, 0, flags, q, 0.0, 0.0, 0.0, 0)


def rangefinder_msg(metres):
    return mav.MAVLink_distance_sensor_message(0, 10, 4000, round(metres * 100), 0, 0, 25, 0)


def position_msg(n, e, d):
    return mav.MAVLink_local_position_ned_message(0, n, e, d, 0.0, 0.0, 0.0)


def telemetry(vehicle=None, gimbal=None, earth=False, height=HEIGHT, position=None, rx=CAPTURE):
    t = Telemetry()
    if vehicle is not None:
        t.update(attitude_msg(*vehicle), rx)
    if gimbal is not None:
        t.update(gimbal_msg(*gimbal, earth), rx)
    if height is not None:
        t.update(rangefinder_msg(height), rx)
    if position is not None:
        t.update(position_msg(*position), rx)
    return t


def solve(pixel, tel, cam=None, link=None, capture=CAPTURE, now=CAPTURE, limits=None):
    cam = cam or CameraConfig(hfov_deg=HFOV)
    intr = intrinsics_for(cam, W, H)
    return solve_target(pixel, intr, cam, link or MavlinkConfig(), tel, capture, now, limits)


def assert_angles(tgt, ray):
    """The sent angles are the oracle's, and ArduPilot's rebuilt line of sight is the oracle's ray."""
    assert (tgt.angle_x, tgt.angle_y) == pytest.approx(oracle.ardupilot_angles(ray), abs=EXACT)
    los = oracle.ardupilot_los(tgt.angle_x, tgt.angle_y)
    assert los == pytest.approx(ray / np.linalg.norm(ray), abs=EXACT)


PIXEL = (230.0, 75.0)
R_M = oracle.mount_ray(*PIXEL, FX, FX, CX, CY)
VEHICLE = (0.12, -0.08, 0.7)  # tilted and yawed


def test_fixed_camera_straight_down_level_vehicle():
    tgt, why = solve(PIXEL, telemetry(vehicle=(0.0, 0.0, 0.0)))
    r_b = oracle.body_from_fixed_mount(R_M, (0.0, math.radians(-90), 0.0))
    assert why == "" and tgt.frame == "BODY_FRD" and tgt.form == "angles"
    assert_angles(tgt, r_b)
    assert tgt.angle_x > 0 and tgt.angle_y < 0  # right of and above the centre: body +y, +x (spec §2)
    assert tgt.distance == pytest.approx(HEIGHT * np.linalg.norm(r_b) / r_b[2], rel=1e-9)


@pytest.mark.parametrize("mount", [(0.0, -90.0, 0.0), (10.0, -75.0, 0.0), (0.0, -80.0, 30.0),
                                   (-8.0, -60.0, -45.0)])  # fmt: skip
def test_fixed_mount_roll_pitch_yaw_on_a_tilted_vehicle(mount):
    cam = CameraConfig(hfov_deg=HFOV, mount_roll_deg=mount[0], mount_pitch_deg=mount[1],
                       mount_yaw_deg=mount[2])  # fmt: skip
    tel = telemetry(vehicle=VEHICLE)
    r_b = oracle.body_from_fixed_mount(R_M, tuple(math.radians(a) for a in mount))
    body, _ = solve(PIXEL, tel, cam)
    assert_angles(body, r_b)  # a body-fixed camera: the vehicle's tilt does not enter BODY_FRD
    local, _ = solve(PIXEL, tel, cam, MavlinkConfig(frame="LOCAL_FRD"))
    r_n = oracle.attitude(*VEHICLE).apply(r_b)
    assert local.frame == "LOCAL_FRD"
    assert_angles(local, oracle.local_frd_from_earth(r_n, VEHICLE[2]))
    assert body.distance == pytest.approx(HEIGHT * np.linalg.norm(r_n) / r_n[2], rel=1e-9)


GIMBALS = [  # (roll, pitch, yaw) of a horizon-stabilised gimbal
    (0.0, math.radians(-90), 0.0),
    (math.radians(12), math.radians(-80), 0.0),  # gimbal roll
    (0.0, math.radians(-60), 0.0),  # gimbal pitch
    (0.0, math.radians(-75), math.radians(35)),  # gimbal yaw
    (math.radians(-7), math.radians(-70), math.radians(-120)),  # all three
]


@pytest.mark.parametrize("gimbal", GIMBALS)
@pytest.mark.parametrize("earth", [False, True], ids=["yaw-body", "yaw-earth"])
def test_stabilised_gimbal_body_and_local_frd(gimbal, earth):
    tel = telemetry(vehicle=VEHICLE, gimbal=gimbal, earth=earth)
    r_n = oracle.earth_ray(R_M, gimbal, VEHICLE[2], earth)
    body, why = solve(PIXEL, tel)
    assert why == ""
    assert_angles(body, oracle.body_from_earth(r_n, VEHICLE))
    local, _ = solve(PIXEL, tel, link=MavlinkConfig(frame="LOCAL_FRD"))
    assert_angles(local, oracle.local_frd_from_earth(r_n, VEHICLE[2]))
    assert body.distance == pytest.approx(HEIGHT * np.linalg.norm(r_n) / r_n[2], rel=1e-9)


def test_earth_and_body_referenced_yaw_differ_by_the_vehicle_heading():
    """The same reported yaw means different rays; earth yaw = vehicle heading + body yaw gives the same."""
    g_body = (0.0, math.radians(-70), math.radians(20))
    g_earth = (0.0, math.radians(-70), math.radians(20) + VEHICLE[2])
    a, _ = solve(PIXEL, telemetry(vehicle=VEHICLE, gimbal=g_body, earth=False))
    b, _ = solve(PIXEL, telemetry(vehicle=VEHICLE, gimbal=g_body, earth=True))
    c, _ = solve(PIXEL, telemetry(vehicle=VEHICLE, gimbal=g_earth, earth=True))
    assert abs(a.angle_x - b.angle_x) + abs(a.angle_y - b.angle_y) > math.radians(5)
    assert (c.angle_x, c.angle_y) == pytest.approx((a.angle_x, a.angle_y), abs=EXACT)


def test_mount_status_centidegrees_body_relative_yaw():
    tel = telemetry(vehicle=VEHICLE)
    pitch, roll, yaw = -7500, 500, 2500  # centidegrees: pointing_a pitch, _b roll, _c yaw
    tel.update(mav.MAVLink_mount_status_message(0, 0, pitch, roll, yaw), CAPTURE)
    gimbal = tuple(math.radians(c / 100) for c in (roll, pitch, yaw))
    r_n = oracle.earth_ray(R_M, gimbal, VEHICLE[2], yaw_earth=False)
    tgt, _ = solve(PIXEL, tel)
    assert_angles(tgt, oracle.body_from_earth(r_n, VEHICLE))


@pytest.mark.parametrize("gimbal", [None, GIMBALS[4]])
def test_px4_tangents_of_the_body_ray(gimbal):
    tel = telemetry(vehicle=VEHICLE, gimbal=gimbal, earth=True)
    if gimbal is None:
        r_b = oracle.body_from_fixed_mount(R_M, (0.0, math.radians(-90), 0.0))
    else:
        r_b = oracle.body_from_earth(oracle.earth_ray(R_M, gimbal, VEHICLE[2], True), VEHICLE)
    tgt, _ = solve(PIXEL, tel, link=MavlinkConfig(px4_mode="tangents"))
    assert tgt.form == "tangents" and tgt.frame == "BODY_FRD"
    assert (tgt.angle_x, tgt.angle_y) == pytest.approx(oracle.px4_tangents(r_b), abs=EXACT)


@pytest.mark.parametrize("gimbal", [None, GIMBALS[3]])
def test_px4_local_ned_is_where_the_ray_meets_the_ground(gimbal):
    pos = (5.0, -3.0, -HEIGHT)
    tel = telemetry(vehicle=VEHICLE, gimbal=gimbal, position=pos)
    if gimbal is None:
        r_n = oracle.attitude(*VEHICLE).apply(
            oracle.body_from_fixed_mount(R_M, (0.0, math.radians(-90), 0.0))
        )
    else:
        r_n = oracle.earth_ray(R_M, gimbal, VEHICLE[2], False)
    tgt, _ = solve(PIXEL, tel, link=MavlinkConfig(px4_mode="local_ned"))
    assert tgt.form == "local_ned" and tgt.frame == "LOCAL_NED"
    assert tgt.position == pytest.approx(tuple(oracle.ground_point(pos, r_n, HEIGHT)), abs=1e-9)
    assert tgt.position[2] == pytest.approx(0.0, abs=1e-9)  # on the ground


@settings(max_examples=150, deadline=None)
@given(
    u=st.floats(0, W), v=st.floats(0, H),
    g_roll=st.floats(-25, 25), g_pitch=st.floats(-89, -40), g_yaw=st.floats(-180, 180),
    v_roll=st.floats(-30, 30), v_pitch=st.floats(-30, 30), v_yaw=st.floats(-180, 180),
    earth=st.booleans(), local=st.booleans(),
)  # fmt: skip
def test_any_gimbal_pose_matches_the_oracle(
    u, v, g_roll, g_pitch, g_yaw, v_roll, v_pitch, v_yaw, earth, local
):
    gimbal = tuple(math.radians(a) for a in (g_roll, g_pitch, g_yaw))
    vehicle = tuple(math.radians(a) for a in (v_roll, v_pitch, v_yaw))
    r_n = oracle.earth_ray(oracle.mount_ray(u, v, FX, FX, CX, CY), gimbal, vehicle[2], earth)
    ray = oracle.local_frd_from_earth(r_n, vehicle[2]) if local else oracle.body_from_earth(r_n, vehicle)
    assume(abs(ray[2]) > 1e-3 * np.linalg.norm(ray))  # clear of the horizon either way
    tel = telemetry(vehicle=vehicle, gimbal=gimbal, earth=earth)
    tgt, why = solve((u, v), tel, link=MavlinkConfig(frame="LOCAL_FRD" if local else "BODY_FRD"), limits=WIDE)
    if ray[2] < 0:
        assert tgt is None and "below" in why
    else:
        assert_angles(tgt, ray)


# --- staleness windows: just inside and just outside each limit ----------------------------------


@pytest.mark.parametrize("offset", [-ATTITUDE_MATCH_NS, ATTITUDE_MATCH_NS])
def test_attitude_within_the_match_window_of_the_exposure_is_used(offset):
    tel = telemetry(vehicle=VEHICLE, height=None, rx=CAPTURE + offset)
    tgt, why = solve(PIXEL, tel, link=MavlinkConfig(frame="LOCAL_FRD"), now=CAPTURE + abs(offset))
    assert why == "" and tgt is not None


@pytest.mark.parametrize("offset", [-ATTITUDE_MATCH_NS - 1, ATTITUDE_MATCH_NS + 1])
def test_attitude_just_outside_the_match_window_is_not(offset):
    tel = telemetry(vehicle=VEHICLE, height=None, rx=CAPTURE + offset)
    tgt, why = solve(PIXEL, tel, link=MavlinkConfig(frame="LOCAL_FRD"), now=CAPTURE + abs(offset))
    assert tgt is None and why == "no vehicle attitude near the exposure time"


def test_the_attitude_match_window_is_200_ms():
    assert ATTITUDE_MATCH_NS == 200_000_000  # the docs and the spec name this number


@pytest.mark.parametrize("sign", [-1, 1])
def test_gimbal_pose_must_match_the_exposure(sign):
    """The gimbal sample nearest the exposure, within limits.gimbal_match_ms (100 ms) either side."""
    gimbal = GIMBALS[3]
    expected = oracle.body_from_earth(oracle.earth_ray(R_M, gimbal, VEHICLE[2], False), VEHICLE)
    tel = telemetry(vehicle=VEHICLE, rx=CAPTURE)
    tel.update(gimbal_msg(*gimbal, False), CAPTURE + sign * GIMBAL_MATCH_NS)
    inside, why = solve(PIXEL, tel, now=CAPTURE + GIMBAL_MATCH_NS)
    assert why == ""
    assert_angles(inside, expected)
    late = telemetry(vehicle=VEHICLE, rx=CAPTURE)
    late.update(gimbal_msg(*gimbal, False), CAPTURE + sign * (GIMBAL_MATCH_NS + 1))
    tgt, why = solve(PIXEL, late, now=CAPTURE + GIMBAL_MATCH_NS + 1)
    assert tgt is None and why == "gimbal attitude is stale"  # never fall back to the fixed mount


def test_the_gimbal_match_window_is_100_ms():
    assert LimitsConfig().gimbal_match_ms == 100.0


def test_height_age_limit_rangefinder_then_relative_altitude():
    tel = telemetry(vehicle=VEHICLE, rx=CAPTURE)
    inside, _ = solve(PIXEL, tel, now=CAPTURE + TELEMETRY_MAX_AGE_NS)
    assert inside.distance > HEIGHT
    outside, why = solve(PIXEL, tel, now=CAPTURE + TELEMETRY_MAX_AGE_NS + 1)
    assert why == "" and outside.distance == 0.0  # unknown range: 0, the autopilot uses its own
    alt = telemetry(vehicle=VEHICLE, height=None, rx=CAPTURE)
    alt.update(mav.MAVLink_global_position_int_message(0, 0, 0, 0, 20_000, 0, 0, 0, 0), CAPTURE + 1)
    assert solve(PIXEL, alt, now=CAPTURE + 1 + TELEMETRY_MAX_AGE_NS)[0].distance > 20.0
    assert solve(PIXEL, alt, now=CAPTURE + 2 + TELEMETRY_MAX_AGE_NS)[0].distance == 0.0


def test_the_telemetry_age_limit_is_1_s():
    assert TELEMETRY_MAX_AGE_NS == 1_000_000_000


EDGES = [(ATTITUDE_MATCH_NS, True), (ATTITUDE_MATCH_NS + 1, False), (-ATTITUDE_MATCH_NS, True),
         (-ATTITUDE_MATCH_NS - 1, False)]  # fmt: skip


@pytest.mark.parametrize(("offset", "ok"), EDGES)
def test_local_ned_position_must_match_the_exposure(offset, ok):
    tel = telemetry(vehicle=VEHICLE, rx=CAPTURE)
    tel.update(position_msg(5.0, -3.0, -HEIGHT), CAPTURE + offset)
    tgt, why = solve(PIXEL, tel, link=MavlinkConfig(px4_mode="local_ned"), now=CAPTURE)
    assert (tgt is not None) == ok
    if not ok:
        assert why == "LOCAL_NED needs attitude, local position and a height"


# --- the whole Target, and the refusals by their reason --------------------------------------------


def _body_ray_down():
    return oracle.body_from_fixed_mount(R_M, (0.0, math.radians(-90), 0.0))


def test_every_target_form_carries_distance_and_body_ray():
    pos = (5.0, -3.0, -HEIGHT)
    tel = telemetry(vehicle=(0.0, 0.0, 0.3), position=pos)
    r_b = _body_ray_down()
    slant = HEIGHT * np.linalg.norm(r_b) / r_b[2]
    for mode in ("off", "tangents", "local_ned"):
        tgt, why = solve(PIXEL, tel, link=MavlinkConfig(px4_mode=mode))
        assert why == ""
        assert tgt.distance == pytest.approx(slant, rel=1e-9)
        assert tgt.ray_body == pytest.approx(tuple(r_b), abs=1e-12)
        if mode == "local_ned":
            assert (tgt.angle_x, tgt.angle_y) == pytest.approx(oracle.ardupilot_angles(r_b), abs=EXACT)
        else:
            assert tgt.position is None


def test_ignoring_the_gimbal_uses_the_fixed_mount():
    cam = CameraConfig(hfov_deg=HFOV, use_gimbal_attitude=False)
    tel = telemetry(vehicle=VEHICLE, gimbal=GIMBALS[4], earth=True)
    tgt, _ = solve(PIXEL, tel, cam)
    assert_angles(tgt, _body_ray_down())


def test_a_gimbal_that_reported_once_is_never_replaced_by_the_fixed_mount():
    tel = telemetry(vehicle=VEHICLE, gimbal=GIMBALS[3])
    tel.clear()  # an autopilot reboot drops the gimbal sample; `gimbal_seen` stays
    tel.update(attitude_msg(*VEHICLE), CAPTURE)
    tgt, why = solve(PIXEL, tel)
    assert tgt is None and why == "gimbal attitude is stale"


def test_earth_referenced_gimbal_yaw_needs_the_vehicle_attitude():
    tel = telemetry(vehicle=None, gimbal=GIMBALS[3], earth=True)
    tgt, why = solve(PIXEL, tel, link=MavlinkConfig(frame="LOCAL_FRD"))
    assert tgt is None and why == "gimbal yaw is earth-referenced but no vehicle attitude"


def test_a_ray_above_the_frame_is_refused_by_name():
    cam = CameraConfig(hfov_deg=HFOV, mount_pitch_deg=0.0)  # looking forward
    tgt, why = solve((160.0, 10.0), telemetry(vehicle=(0.0, 0.0, 0.0)), cam)
    assert tgt is None and why == "landing ray does not point below the vehicle"


def test_below_the_body_but_above_the_horizon_has_no_distance():
    """A nose-down vehicle with a forward-tilted camera: the ray is below the body's xy-plane (a valid
    BODY_FRD target) but above the horizon, so it never meets the ground: distance 0 (unknown)."""
    cam = CameraConfig(hfov_deg=HFOV, mount_pitch_deg=-20.0)
    vehicle = (0.0, math.radians(40), 0.0)  # nose up 40 deg: the camera looks 20 deg above the horizon
    tgt, why = solve((160.0, 120.0), telemetry(vehicle=vehicle), cam, limits=WIDE)
    r_b = oracle.body_from_fixed_mount(oracle.mount_ray(160, 120, FX, FX, CX, CY), (0, math.radians(-20), 0))
    assert oracle.attitude(*vehicle).apply(r_b)[2] < 0 < r_b[2]  # the situation described
    assert why == "" and tgt.distance == 0.0


def test_local_ned_needs_a_height():
    tel = telemetry(vehicle=VEHICLE, height=None, position=(5.0, -3.0, -HEIGHT))
    tgt, why = solve(PIXEL, tel, link=MavlinkConfig(px4_mode="local_ned"))
    assert tgt is None and why == "LOCAL_NED needs attitude, local position and a height"
    low = telemetry(vehicle=(0.0, 0.0, 0.0), height=0.5, position=(1.0, 2.0, -0.5))
    tgt, why = solve(PIXEL, low, link=MavlinkConfig(px4_mode="local_ned"))
    assert why == "" and 0.5 < tgt.distance < 1.0 and tgt.position[2] == pytest.approx(0.0, abs=1e-9)


# --- the limits at their edges, each refusal by its reason (from mutation testing) ----------------
CENTRE = (CX, CY)


def test_the_limits_are_inclusive_a_value_exactly_at_a_limit_is_accepted():
    """Level vehicle, camera straight down, the centre pixel, 12 m: tilt, off-axis and off-nadir
    angles are exactly 0 and the slant range exactly 12 m, so limits of 0 deg and 12 m still pass."""
    at_the_edge = LimitsConfig(
        max_tilt_deg=0.0, max_off_nadir_deg=0.0, max_off_axis_deg=0.0, max_distance_m=12.0
    )
    tgt, why = solve(CENTRE, telemetry(vehicle=(0.0, 0.0, 0.0)), limits=at_the_edge)
    assert why == "" and tgt.distance == 12.0
    assert (tgt.angle_x, tgt.angle_y) == pytest.approx((0.0, 0.0), abs=1e-12)


@pytest.mark.parametrize(
    ("pixel", "roll_deg", "limits", "why"),
    [
        ((0.0, 0.0), 0.0, dict(max_off_axis_deg=10.0), "landing ray outside the camera's usable cone"),
        (CENTRE, 30.0, dict(max_tilt_deg=20.0), "vehicle tilted beyond limits.max_tilt_deg"),
        # the camera axis is the body's down axis: 0 deg from body z, but 30 deg from the vertical
        (CENTRE, 30.0, dict(max_off_nadir_deg=20.0), "landing ray too far off nadir"),
        (CENTRE, 0.0, dict(max_distance_m=11.9), "target beyond limits.max_distance_m"),
    ],
)
def test_each_limit_refuses_with_its_own_reason(pixel, roll_deg, limits, why):
    lim = dataclasses.replace(WIDE, **limits)
    tel = telemetry(vehicle=(math.radians(roll_deg), 0.0, 0.0))
    assert solve(pixel, tel, limits=WIDE)[0] is not None  # within the wide limits: a target
    tgt, reason = solve(pixel, tel, limits=lim)
    assert tgt is None and reason == why


def test_a_levelled_gimbal_with_no_vehicle_attitude_gives_a_local_frd_target_without_a_body_ray():
    """LOCAL_FRD needs only the gimbal's horizon-referenced pose; the body ray needs the attitude."""
    tel = telemetry(gimbal=(0.0, -math.pi / 2, 0.0))
    tgt, why = solve(PIXEL, tel, link=MavlinkConfig(frame="LOCAL_FRD"), limits=WIDE)
    assert why == "" and tgt.frame == "LOCAL_FRD" and tgt.ray_body is None
    assert solve(PIXEL, tel, limits=WIDE) == (None, "no vehicle attitude near the exposure time")  # BODY_FRD


def test_the_configured_distortion_reaches_the_intrinsics():
    cam = CameraConfig(hfov_deg=HFOV, distortion=[-0.2, 0.05, 0.001, -0.001])
    assert intrinsics_for(cam, W, H).distortion == (-0.2, 0.05, 0.001, -0.001)


def test_angle_between_directions():
    from payload.service.targeting import _angle_deg

    assert _angle_deg((0, 0, 5), (0.0, 0.0, 1.0)) == 0.0  # lengths do not matter
    assert _angle_deg((3.0, 0.0, 3.0), (0.0, 0.0, 0.5)) == pytest.approx(45.0)
    assert _angle_deg((2.0, 0.0, 0.0), (0.0, 0.0, 7.0)) == pytest.approx(90.0)
    assert _angle_deg((0.0, 0.0, -1.0), (0.0, 0.0, 3.0)) == 180.0
    # v.v / (|v| |v|) rounds a hair beyond +-1 for these: clipped, never NaN (and within a
    # micro-degree: acos's rounding at +-1 differs between numpy builds, 2.4.6 gives 179.9999991)
    up, down = (
        (0.6066357757671799, 0.7294965609839984, 0.5436249914654229),
        (0.9808353387762301, 0.6855419844806947, 0.6504592762678163),
    )
    assert _angle_deg(up, up) == pytest.approx(0.0, abs=1e-5)
    assert _angle_deg(down, tuple(-c for c in down)) == pytest.approx(180.0, abs=1e-5)
    for bad in (
        (0.0, 0.0, 0.0),
        (math.nan, 0.0, 1.0),
        (math.inf, 0.0, 1.0),
    ):  # no direction: outside every cone
        assert _angle_deg(bad, (0.0, 0.0, 1.0)) == 180.0
        assert _angle_deg((0.0, 0.0, 1.0), bad) == 180.0


def test_a_fixed_mount_without_vehicle_attitude_still_gives_a_body_frd_target():
    """No attitude: the body ray is known (the mount is fixed) and judged off nadir in the body frame;
    the slant range needs the levelled ray, so the distance is 0 (unknown)."""
    tgt, why = solve(PIXEL, telemetry(vehicle=None), limits=LimitsConfig())
    assert why == "" and tgt.frame == "BODY_FRD" and tgt.distance == 0.0


# --- the nadir pixel: where the vehicle is, for the landing choice -------------------------------


@settings(max_examples=60, deadline=None)
@given(
    roll=st.floats(-25, 25), pitch=st.floats(-25, 25), yaw=st.floats(-180, 180),
    mount=st.sampled_from([(0.0, -90.0, 0.0), (10.0, -75.0, 0.0), (0.0, -80.0, 30.0)]),
)  # fmt: skip
def test_the_nadir_pixel_of_a_fixed_mount_looks_straight_down(roll, pitch, yaw, mount):
    vehicle = tuple(math.radians(a) for a in (roll, pitch, yaw))
    cam = CameraConfig(hfov_deg=HFOV, mount_roll_deg=mount[0], mount_pitch_deg=mount[1],
                       mount_yaw_deg=mount[2], use_gimbal_attitude=False)  # fmt: skip
    px = nadir_pixel(intrinsics_for(cam, W, H), cam, telemetry(vehicle=vehicle), CAPTURE)
    assert px is not None
    r_b = oracle.body_from_fixed_mount(
        oracle.mount_ray(*px, FX, FX, CX, CY), tuple(math.radians(a) for a in mount)
    )
    r_n = oracle.attitude(*vehicle).apply(r_b)
    assert r_n / np.linalg.norm(r_n) == pytest.approx([0.0, 0.0, 1.0], abs=1e-9)


@settings(max_examples=60, deadline=None)
@given(
    g_roll=st.floats(-20, 20), g_pitch=st.floats(-90, -50), g_yaw=st.floats(-180, 180),
    v_yaw=st.floats(-180, 180), earth=st.booleans(),
)  # fmt: skip
def test_the_nadir_pixel_of_a_stabilised_gimbal_looks_straight_down(g_roll, g_pitch, g_yaw, v_yaw, earth):
    gimbal = tuple(math.radians(a) for a in (g_roll, g_pitch, g_yaw))
    vehicle = (0.05, -0.1, math.radians(v_yaw))
    cam = CameraConfig(hfov_deg=HFOV)
    px = nadir_pixel(
        intrinsics_for(cam, W, H), cam, telemetry(vehicle=vehicle, gimbal=gimbal, earth=earth), CAPTURE
    )
    assert px is not None
    r_n = oracle.earth_ray(oracle.mount_ray(*px, FX, FX, CX, CY), gimbal, vehicle[2], earth)
    # 1e-6: the quaternion -> Euler angles read back from the message lose digits at pitch -90 (lock)
    assert r_n / np.linalg.norm(r_n) == pytest.approx([0.0, 0.0, 1.0], abs=1e-6)


def test_a_level_vehicle_with_a_downward_camera_has_its_nadir_at_the_principal_point():
    cam = CameraConfig(hfov_deg=HFOV, use_gimbal_attitude=False)
    px = nadir_pixel(intrinsics_for(cam, W, H), cam, telemetry(vehicle=(0.0, 0.0, 1.0)), CAPTURE)
    assert px == pytest.approx((CX, CY), abs=1e-9)


def test_no_nadir_pixel_without_attitude_or_when_the_camera_faces_away_from_the_ground():
    cam = CameraConfig(hfov_deg=HFOV, use_gimbal_attitude=False)
    intr = intrinsics_for(cam, W, H)
    assert nadir_pixel(intr, cam, telemetry(vehicle=None), CAPTURE) is None
    assert (
        nadir_pixel(intr, cam, telemetry(vehicle=VEHICLE, rx=CAPTURE - 2 * ATTITUDE_MATCH_NS), CAPTURE)
        is None
    )
    ahead = CameraConfig(
        hfov_deg=HFOV, mount_pitch_deg=0.0, use_gimbal_attitude=False
    )  # looks at the horizon
    assert nadir_pixel(intr, ahead, telemetry(vehicle=(0.0, 0.0, 0.0)), CAPTURE) is None


# --- a held target: ground point <-> pixel, for the landing choice -------------------------------


# a pixel of a fixed-mount camera on a tilted, turned vehicle anywhere within 50 m of home
PIXEL_ON_A_FIXED_MOUNT = dict(
    roll=st.floats(-20, 20), pitch=st.floats(-20, 20), yaw=st.floats(-180, 180),
    u=st.floats(0, W), v=st.floats(0, H), n=st.floats(-50, 50), e=st.floats(-50, 50),
    mount=st.sampled_from([(0.0, -90.0, 0.0), (10.0, -75.0, 0.0), (0.0, -80.0, 30.0)]),
)  # fmt: skip


@settings(max_examples=60, deadline=None)
@given(**PIXEL_ON_A_FIXED_MOUNT)
def test_the_ground_point_of_a_pixel_is_where_its_ray_meets_flat_ground(roll, pitch, yaw, u, v, n, e, mount):
    vehicle = tuple(math.radians(a) for a in (roll, pitch, yaw))
    cam = CameraConfig(hfov_deg=HFOV, mount_roll_deg=mount[0], mount_pitch_deg=mount[1],
                       mount_yaw_deg=mount[2], use_gimbal_attitude=False)  # fmt: skip
    pos = (n, e, -HEIGHT - 3.0)  # the local frame's origin (home) need not be the ground below
    tel = telemetry(vehicle=vehicle, position=pos)
    got = ground_point((u, v), intrinsics_for(cam, W, H), camera_pose(cam, tel, CAPTURE, WIDE), HEIGHT)
    mount_rad = tuple(math.radians(a) for a in mount)
    r_b = oracle.body_from_fixed_mount(oracle.mount_ray(u, v, FX, FX, CX, CY), mount_rad)
    r_n = oracle.attitude(*vehicle).apply(r_b)
    assume(r_n[2] > 0.05)  # the ray reaches the ground within sight
    assert got == pytest.approx(tuple(oracle.ground_point(pos, r_n, HEIGHT)), abs=1e-6)


@settings(max_examples=60, deadline=None)
@given(
    roll=st.floats(-20, 20), pitch=st.floats(-20, 20), yaw=st.floats(-180, 180),
    n=st.floats(-8, 8), e=st.floats(-8, 8), gn=st.floats(-6, 6), ge=st.floats(-6, 6),
    gimbal=st.one_of(st.none(), st.tuples(st.floats(-10, 10), st.floats(-90, -60), st.floats(-30, 30))),
    earth=st.booleans(),
)  # fmt: skip
def test_a_ground_point_appears_where_the_oracle_projects_it_from_the_current_pose(
    roll, pitch, yaw, n, e, gn, ge, gimbal, earth
):
    """Seen again from another pose (the vehicle moved, tilted and turned; fixed mount or gimbal)."""
    vehicle = tuple(math.radians(a) for a in (roll, pitch, yaw))
    pos = (n, e, -HEIGHT)
    point = (gn, ge, 0.0)
    g_rad = tuple(math.radians(a) for a in gimbal) if gimbal else None
    cam = CameraConfig(hfov_deg=HFOV, use_gimbal_attitude=gimbal is not None)
    tel = telemetry(vehicle=vehicle, gimbal=g_rad, earth=earth, position=pos)
    got = pixel_of_ground_point(point, intrinsics_for(cam, W, H), camera_pose(cam, tel, CAPTURE, WIDE))
    r_n = np.subtract(point, pos)
    if g_rad is None:
        r_m = (
            oracle.attitude(*(math.radians(a) for a in (0.0, -90.0, 0.0)))
            .inv()
            .apply(oracle.body_from_earth(r_n, vehicle))
        )
    else:
        gim = oracle.attitude(*g_rad)
        if not earth:
            gim = oracle.Rotation.from_euler("Z", vehicle[2]) * gim
        r_m = gim.inv().apply(r_n)
    assume(r_m[0] > 0.05)
    # 1e-5 px: the gimbal's quaternion -> Euler angles read back from the message lose a few digits
    assert got == pytest.approx(oracle.mount_pixel(r_m, FX, FX, CX, CY), abs=1e-5)


def test_a_ground_point_seen_again_from_the_same_pose_is_the_same_pixel():
    cam = CameraConfig(hfov_deg=HFOV, use_gimbal_attitude=False)
    intr = intrinsics_for(cam, W, H)
    pose = camera_pose(
        cam, telemetry(vehicle=(0.1, -0.05, 0.7), position=(3.0, -2.0, -HEIGHT)), CAPTURE, WIDE
    )
    point = ground_point((250.0, 40.0), intr, pose, HEIGHT)
    assert pixel_of_ground_point(point, intr, pose) == pytest.approx((250.0, 40.0), abs=1e-9)


def test_no_pose_without_attitude_and_position_at_the_exposure_nor_with_a_silent_gimbal():
    cam = CameraConfig(hfov_deg=HFOV, use_gimbal_attitude=False)
    level, pos = (0.0, 0.0, 0.0), (0.0, 0.0, -HEIGHT)
    assert camera_pose(cam, telemetry(vehicle=level, position=pos), CAPTURE) is not None
    assert camera_pose(cam, telemetry(vehicle=level), CAPTURE) is None  # no position
    assert camera_pose(cam, telemetry(position=pos), CAPTURE) is None  # no attitude
    late = telemetry(vehicle=level, position=pos, rx=CAPTURE - 2 * ATTITUDE_MATCH_NS)
    assert camera_pose(cam, late, CAPTURE) is None  # not at the exposure
    on_gimbal = CameraConfig(hfov_deg=HFOV, use_gimbal_attitude=True)
    silent = telemetry(vehicle=level, gimbal=(0.0, -1.5, 0.0), position=pos, rx=CAPTURE - 2 * GIMBAL_MATCH_NS)
    silent.update(attitude_msg(*level), CAPTURE)
    silent.update(position_msg(*pos), CAPTURE)
    assert camera_pose(on_gimbal, silent, CAPTURE) is None  # the gimbal reported, but not at the exposure


def test_no_ground_point_without_a_height_or_above_the_horizon_and_no_pixel_behind_the_camera():
    cam = CameraConfig(hfov_deg=HFOV, use_gimbal_attitude=False)
    intr = intrinsics_for(cam, W, H)
    tel = telemetry(vehicle=(0.0, 0.0, 0.0), position=(0.0, 0.0, -HEIGHT))
    pose = camera_pose(cam, tel, CAPTURE)
    assert ground_point((CX, CY), intr, pose, None) is None
    assert ground_point((CX, CY), intr, pose, 0.0) is None
    assert pixel_of_ground_point((0.0, 0.0, 0.0), intr, pose) == pytest.approx((CX, CY))
    assert pixel_of_ground_point((0.0, 0.0, -2 * HEIGHT), intr, pose) is None  # above the camera
    forward = CameraConfig(hfov_deg=HFOV, use_gimbal_attitude=False, mount_pitch_deg=0.0)
    assert ground_point((CX, 10.0), intr, camera_pose(forward, tel, CAPTURE), HEIGHT) is None  # sky


# --- the E2 window's registration: a frame's view of the ground ----------------------------------


@settings(max_examples=60, deadline=None)
@given(**PIXEL_ON_A_FIXED_MOUNT)
def test_a_frames_ground_homography_takes_each_pixel_where_the_oracle_ray_meets_the_ground(
    roll, pitch, yaw, u, v, n, e, mount
):
    vehicle = tuple(math.radians(a) for a in (roll, pitch, yaw))
    cam = CameraConfig(hfov_deg=HFOV, mount_roll_deg=mount[0], mount_pitch_deg=mount[1],
                       mount_yaw_deg=mount[2], use_gimbal_attitude=False)  # fmt: skip
    pos = (n, e, -HEIGHT - 3.0)
    pose = camera_pose(cam, telemetry(vehicle=vehicle, position=pos), CAPTURE, WIDE)
    h = ground_homography(intrinsics_for(cam, W, H), pose, HEIGHT)
    assert h is not None
    mapped = h @ np.array([u, v, 1.0])
    mount_rad = tuple(math.radians(a) for a in mount)
    r_b = oracle.body_from_fixed_mount(oracle.mount_ray(u, v, FX, FX, CX, CY), mount_rad)
    want = oracle.ground_point(pos, oracle.attitude(*vehicle).apply(r_b), HEIGHT)
    # 0.1 mm: the homography is a least-squares fit (exact in theory here, float noise at 50 m)
    assert mapped[:2] / mapped[2] == pytest.approx(tuple(want[:2]), abs=1e-4)


def test_no_ground_homography_without_a_height_or_for_a_view_that_reaches_the_horizon():
    intr = intrinsics_for(CameraConfig(hfov_deg=HFOV), W, H)
    tel = telemetry(vehicle=(0.0, 0.0, 0.0), position=(0.0, 0.0, -HEIGHT))
    down = CameraConfig(hfov_deg=HFOV, use_gimbal_attitude=False)
    assert ground_homography(intr, camera_pose(down, tel, CAPTURE), None) is None
    assert ground_homography(intr, camera_pose(down, tel, CAPTURE), 0.0) is None
    ahead = CameraConfig(hfov_deg=HFOV, use_gimbal_attitude=False, mount_pitch_deg=-20.0)  # sky in view
    assert ground_homography(intr, camera_pose(ahead, tel, CAPTURE, WIDE), HEIGHT) is None
