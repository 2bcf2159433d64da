"""The divert limit (`perception.max_divert_m`): a landing stays near where it began.

- the landing modes are the ones pymavlink's own mode tables name LAND (and PX4's PRECLAND, which
  the harness sets on PX4 SITL);
- only the autopilot's own HEARTBEAT says the vehicle is landing;
- the reach mask is the pixels whose ground point an independent transform (cv2.perspectiveTransform)
  puts within the radius;
- the pipeline chooses only within reach (the limit's edge no hazard for the room) and nothing without a view;
- the policy anchors the limit where the vehicle was when the landing began and drops it after.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from payload.config import CameraConfig, Config, PerceptionConfig, load_config
from payload.mavlink.telemetry import Telemetry, is_landing_mode
from payload.perception.landing import within_reach
from payload.perception.pipeline import Perception, Reach
from payload.service.app import Service
from payload.service.capture import Frame
from payload.service.decision import DecisionPolicy
from tests.fakes.service import META as SERVICE_META
from tests.fakes.service import LatchedLink
from tests.perception.test_metadata_drives_pipeline import META, SIZE, SPEC, result
from tests.service.test_decision_policy import StandInPerception, decision

CUSTOM = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
QUAD = mav.MAV_TYPE_QUADROTOR
T = 50_000_000_000
HEIGHT = 12.0


# --- which modes land ----------------------------------------------------------------------------


def test_arducopter_lands_in_the_mode_pymavlink_names_land_and_in_no_other():
    for number, name in mavutil.mode_mapping_acm.items():
        landing = is_landing_mode(mav.MAV_AUTOPILOT_ARDUPILOTMEGA, QUAD, CUSTOM, number)
        assert landing == (name == "LAND"), name
    for kind in (mav.MAV_TYPE_HEXAROTOR, mav.MAV_TYPE_OCTOROTOR, mav.MAV_TYPE_HELICOPTER):
        assert is_landing_mode(mav.MAV_AUTOPILOT_ARDUPILOTMEGA, kind, CUSTOM, 9)
    # ArduPlane numbers its modes otherwise (its 9 is not LAND); no custom-mode flag: no mode at all
    assert not is_landing_mode(mav.MAV_AUTOPILOT_ARDUPILOTMEGA, mav.MAV_TYPE_FIXED_WING, CUSTOM, 9)
    assert not is_landing_mode(mav.MAV_AUTOPILOT_ARDUPILOTMEGA, QUAD, 0, 9)


def test_px4_lands_in_auto_land_and_auto_precland_and_in_no_other_mode():
    from tools.sim.vehicle import PX4_SUB  # the harness's PRECLAND, which PX4 SITL accepts

    for name, (base, main, sub) in mavutil.px4_map.items():
        custom = (main << 16) | (sub << 24)
        assert mavutil.interpret_px4_mode(base, custom) == name
        assert is_landing_mode(mav.MAV_AUTOPILOT_PX4, QUAD, base, custom) == (name == "LAND"), name
    precland = (mavutil.PX4_CUSTOM_MAIN_MODE_AUTO << 16) | (PX4_SUB["PRECLAND"] << 24)
    assert is_landing_mode(mav.MAV_AUTOPILOT_PX4, QUAD, CUSTOM, precland)
    assert not is_landing_mode(mav.MAV_AUTOPILOT_GENERIC, QUAD, CUSTOM, 9)


def _heartbeat(sysid: int, compid: int, custom_mode: int, autopilot: int = mav.MAV_AUTOPILOT_ARDUPILOTMEGA):
    return SimpleNamespace(
        get_type=lambda: "HEARTBEAT",
        get_srcSystem=lambda: sysid,
        get_srcComponent=lambda: compid,
        autopilot=autopilot,
        type=QUAD,
        base_mode=CUSTOM,
        custom_mode=custom_mode,
        system_status=mav.MAV_STATE_ACTIVE,
    )


def test_only_the_autopilots_own_heartbeat_says_the_vehicle_is_landing():
    svc = Service(load_config(None, [("camera.hfov_deg", "60")]), recipes=["unused"], meta=SERVICE_META)
    svc.session.link = LatchedLink()
    tel = svc.session.telemetry

    def others(mode: int) -> None:
        svc.session.handle(_heartbeat(7, 1, mode))  # another vehicle
        svc.session.handle(_heartbeat(1, 2, mode))  # another flight controller component of ours
        svc.session.handle(_heartbeat(1, 191, mode, mav.MAV_AUTOPILOT_INVALID))  # a companion computer

    def landing() -> bool:
        return tel.landing(svc.session.clock_ns(), 3_000_000_000)

    others(9)  # LAND
    assert not landing()
    svc.session.handle(_heartbeat(1, 1, 9))
    assert landing()
    others(5)  # LOITER
    assert landing()
    svc.session.handle(_heartbeat(1, 1, 5))
    assert not landing()
    others(9)
    assert not landing()


def test_a_landing_heartbeat_says_nothing_once_it_is_old():
    tel = Telemetry()
    tel.update(_heartbeat(1, 1, 9), T)
    assert tel.landing(T + 3_000_000_000, 3_000_000_000)
    assert not tel.landing(T + 3_000_000_001, 3_000_000_000)
    tel.clear()  # an autopilot reboot
    assert not tel.landing(T, 3_000_000_000)


# --- the reach mask ------------------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(
    scale=st.floats(0.02, 0.3), turn=st.floats(-math.pi, math.pi),
    n0=st.floats(-30, 30), e0=st.floats(-30, 30),
    tilt=st.tuples(st.floats(-1e-3, 1e-3), st.floats(-1e-3, 1e-3)), flip=st.booleans(),
    an=st.floats(-20, 20), ae=st.floats(-20, 20), radius=st.floats(0.5, 8.0),
    sign=st.sampled_from([1.0, -1.0]),
)  # fmt: skip
def test_the_reach_mask_holds_the_pixels_an_independent_transform_puts_within_the_radius(
    scale, turn, n0, e0, tilt, flip, an, ae, radius, sign
):
    h, w = 24, 40
    c, s = math.cos(turn) * scale, math.sin(turn) * scale
    m = np.array([[c, -s, n0], [s, c, e0], [tilt[0], tilt[1], 1.0]])
    if flip:  # a mirrored camera (image x to the west)
        m[:2, 0] *= -1
    got = within_reach((h, w), sign * m, (an, ae), radius)  # a homography's overall sign is free
    xs, ys = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    pts = np.stack([xs.ravel(), ys.ravel()], axis=1).reshape(-1, 1, 2)
    ground = cv2.perspectiveTransform(pts, m).reshape(h, w, 2)
    dist = np.hypot(ground[..., 0] - an, ground[..., 1] - ae)
    clear = np.abs(dist - radius) > 1e-6  # pixels on the circle itself may fall either way
    assert np.array_equal(got[clear], (dist <= radius)[clear])


def test_pixels_beyond_the_horizon_are_out_of_reach_even_where_their_mirror_image_is_near():
    """den = 1 - 0.05 x changes sign at x = 20: a pixel right of it maps (through the projective
    plane) to a point behind the camera. Pixel (30, 10) 'maps' to (-60, -20); it is not ground."""
    m = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-0.05, 0.0, 1.0]])
    got = within_reach((24, 40), m, (-60.0, -20.0), 1.0)
    assert not got[10, 30] and not got.any()
    assert within_reach((24, 40), m, (5.0 / 0.75, 10.0 / 0.75), 1e-9)[10, 5]


# --- the pipeline chooses within reach -----------------------------------------------------------


def _metres(u_m: float, v_m: float) -> np.ndarray:
    """A view of 0.1 m per source pixel: pixel (u, v) sees (north, east) = (0.1 u + u_m, 0.1 v + v_m)."""
    return np.array([[0.1, 0.0, u_m], [0.0, 0.1, v_m], [0.0, 0.0, 1.0]])


def test_the_landing_pixel_lies_within_reach_with_its_room_measured_against_hazards_only():
    """All ground safe: without a limit the most open spot is the centre; with a 0.6 m limit round
    the ground of pixel (6, 5) the choice lies within 0.6 m of it and is, to the chamfer's pixel,
    the in-reach pixel farthest from the frame's edge (an oracle by brute force): the limit's edge
    is no hazard (counted as one, the choice would be (6, 5) itself, 6 px from everything)."""
    clear = np.full((SIZE, SIZE), 0.9, np.float32)
    cfg = PerceptionConfig(e1=False, e2=False, min_clearance_px=1.0, hysteresis_px=0.0)
    cfg.ample_clearance_px = 0.0

    def choose(reach: Reach | None = None):
        return Perception(META, cfg, SPEC).decide(result(clear), 0.0, (SIZE, SIZE), reach=reach)

    free = choose()
    assert free.landing_px is not None and math.dist(free.landing_px, (15.5, 15.5)) <= 1.0
    reach = Reach(_metres(0.0, 0.0), (0.6, 0.5), 0.6)
    limited = choose(reach)
    ys, xs = np.mgrid[0:SIZE, 0:SIZE]
    in_reach = (0.1 * xs - 0.6) ** 2 + (0.1 * ys - 0.5) ** 2 <= 0.6**2 + 1e-12
    room = np.minimum.reduce([xs + 1, ys + 1, SIZE - xs, SIZE - ys])  # to the frame's outside
    u, v = limited.landing_px
    assert math.dist((0.1 * u, 0.1 * v), (0.6, 0.5)) <= 0.6 + 1e-9
    assert limited.clearance_px == pytest.approx(room[round(v), round(u)])
    assert limited.clearance_px >= room[in_reach].max() - 1.0 > 6.0
    assert limited.square_safe  # the verdict on the site is the model's, not the limit's
    far = Reach(_metres(0.0, 0.0), (40.0, 40.0), 0.6)  # nothing of this view within reach
    assert choose(far).landing_px is None
    blind = Reach(None, (0.6, 0.5), 0.6)  # no view of the ground: the limit cannot be kept
    assert choose(blind).landing_px is None


# --- the policy anchors the limit where the landing began ----------------------------------------


def _tel_at(tel: Telemetry, north: float, east: float, rx: int, mode: int | None = 9) -> Telemetry:
    tel.update(mav.MAVLink_attitude_message(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0), rx)
    tel.update(mav.MAVLink_local_position_ned_message(0, north, east, -HEIGHT, 0.0, 0.0, 0.0), rx)
    tel.update(mav.MAVLink_distance_sensor_message(0, 10, 4000, round(HEIGHT * 100), 0, 0, 25, 0), rx)
    if mode is not None:
        tel.update(_heartbeat(1, 1, mode), rx)
    return tel


def _policy(tel: Telemetry, max_divert_m: float = 20.0) -> DecisionPolicy:
    cfg = Config(
        camera=CameraConfig(hfov_deg=60.0, use_gimbal_attitude=False),
        perception=PerceptionConfig(max_divert_m=max_divert_m),
    )
    from payload.mavlink.announce import Announcer

    return DecisionPolicy(cfg, tel, Announcer(min_interval_s=0.0))


def _frame(t_ns: int) -> Frame:
    return Frame(0, np.zeros((240, 320, 3), np.uint8), t_ns)


def test_the_limit_is_anchored_where_the_vehicle_was_when_the_landing_began():
    tel = _tel_at(Telemetry(), 4.0, -3.0, T, mode=5)  # LOITER: no limit
    p, perc = _policy(tel), StandInPerception(decision())
    p.decide(_frame(T), None, perc, T)
    assert [c["reach"] for c in perc.calls] == [None]
    for i, (n, e) in enumerate([(5.0, -2.0), (9.0, 4.0)]):  # LAND from (5, -2), then a walk
        t = T + (i + 1) * 100_000_000
        _tel_at(tel, n, e, t)
        p.decide(_frame(t), None, perc, t)
    first, walked = (c["reach"] for c in perc.calls[1:])
    assert (first.anchor, walked.anchor) == ((5.0, -2.0), (5.0, -2.0))
    assert first.radius_m == 20.0 and first.view is not None
    # the view is this frame's: the principal point (160, 120) sees the vehicle's own ground point
    g = walked.view @ np.array([160.0, 120.0, 1.0])
    assert g[:2] / g[2] == pytest.approx((9.0, 4.0), abs=1e-6)
    assert perc.calls[-1]["view"] is None  # the view registers E2 only when e2_register is on
    t = T + 500_000_000
    _tel_at(tel, 9.0, 4.0, t, mode=5)  # out of LAND: dropped
    p.decide(_frame(t), None, perc, t)
    t += 100_000_000
    _tel_at(tel, 12.0, 4.0, t)  # a new landing anchors anew
    p.decide(_frame(t), None, perc, t)
    assert perc.calls[-2]["reach"] is None and perc.calls[-1]["reach"].anchor == (12.0, 4.0)


def test_no_limit_when_off_and_no_target_while_the_limit_has_no_view_of_the_ground():
    tel = _tel_at(Telemetry(), 0.0, 0.0, T)
    perc = StandInPerception(decision())
    assert _policy(tel, 0.0).decide(_frame(T), None, perc, T) is not None  # 0: off
    assert perc.calls[0]["reach"] is None and PerceptionConfig().max_divert_m == 20.0  # the default
    blind = Telemetry()  # landing, a position, no height: no view
    blind.update(mav.MAVLink_attitude_message(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0), T)
    blind.update(mav.MAVLink_local_position_ned_message(0, 0.0, 0.0, -HEIGHT, 0.0, 0.0, 0.0), T)
    blind.update(_heartbeat(1, 1, 9), T)
    p = _policy(blind)
    assert p.decide(_frame(T), None, StandInPerception(decision()), T) is None
    assert p.no_target_reason == "divert limit set but no view of the ground (pose or height unknown)"


def test_a_negative_divert_limit_is_a_config_error():
    from payload.errors import ConfigError

    with pytest.raises(ConfigError, match=r"perception\.max_divert_m"):
        load_config(None, [("perception.max_divert_m", "-1")])
