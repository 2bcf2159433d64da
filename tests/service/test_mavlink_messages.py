"""Message builders, connection strings, TIMESYNC, STATUSTEXT limiter, telemetry, reboot detection."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from payload.errors import ConfigError
from payload.mavlink import messages as mm
from payload.mavlink.announce import Announcer
from payload.mavlink.connection import ConnectionSpec, parse_connection
from payload.mavlink.telemetry import RebootDetector, Telemetry
from payload.mavlink.timesync import TimesyncEstimator


def _wire(msg, sysid=1, compid=191):
    """Pack as our link would and parse back with an independent MAVLink object."""
    packer = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    buf = msg.pack(packer)
    parser = mav.MAVLink(None)
    return buf, parser.decode(bytearray(buf))


def test_heartbeat_is_onboard_controller_with_health_status():
    buf, m = _wire(mm.heartbeat("active"))
    assert buf[0] == 0xFD
    assert (m.type, m.autopilot, m.system_status) == (18, 8, mav.MAV_STATE_ACTIVE)
    assert m.get_srcComponent() == 191
    assert _wire(mm.heartbeat("degraded"))[1].system_status == mav.MAV_STATE_CRITICAL
    assert _wire(mm.heartbeat("standby"))[1].system_status == mav.MAV_STATE_STANDBY


def test_landing_target_angles_body_frd_is_mavlink2_with_extensions():
    buf, m = _wire(mm.landing_target_angles(123_456, "BODY_FRD", 0.1, -0.2, 7.5))
    assert buf[0] == 0xFD
    assert m.frame == mav.MAV_FRAME_BODY_FRD and m.position_valid == 0
    assert (m.angle_x, m.angle_y, m.distance) == pytest.approx((0.1, -0.2, 7.5))
    assert m.time_usec == 123_456 and m.type == mav.LANDING_TARGET_TYPE_VISION_OTHER
    assert list(m.q) == [1.0, 0.0, 0.0, 0.0]
    assert _wire(mm.landing_target_angles(1, "LOCAL_FRD", 0.1, 0.1))[1].frame == mav.MAV_FRAME_LOCAL_FRD


def test_landing_target_local_ned_form():
    _, m = _wire(mm.landing_target_local_ned(5, (1.0, -2.0, 10.0), 10.2))
    assert m.frame == mav.MAV_FRAME_LOCAL_NED and m.position_valid == 1
    assert (m.x, m.y, m.z) == pytest.approx((1.0, -2.0, 10.0))


@pytest.mark.parametrize(
    "bad",
    [
        lambda: mm.landing_target_angles(0, "BODY_FRD", 0.1, 0.1),  # no capture time
        lambda: mm.landing_target_angles(1, "BODY_NED", 0.1, 0.1),  # a frame ArduPilot drops
        lambda: mm.landing_target_angles(1, "BODY_FRD", math.nan, 0.1),
        lambda: mm.landing_target_angles(1, "BODY_FRD", 0.1, 0.1, -1.0),
        lambda: mm.landing_target_local_ned(1, (0.0, 0.0, 0.0), 5.0),  # the zero target
        lambda: mm.landing_target_local_ned(1, (1.0, 0.0, 0.0), 0.0),
    ],
)
def test_landing_target_refuses_placeholders(bad):
    with pytest.raises(ValueError):
        bad()


def test_set_message_interval_command():
    _, m = _wire(mm.set_message_interval(1, 1, mav.MAVLINK_MSG_ID_ATTITUDE, 50_000))
    assert m.command == mav.MAV_CMD_SET_MESSAGE_INTERVAL
    assert (m.target_system, m.target_component, m.param1, m.param2) == (1, 1, 30.0, 50_000.0)


def test_timesync_request_and_reply():
    _, req = _wire(mm.timesync_request(42))
    assert (req.tc1, req.ts1) == (0, 42)
    _, rep = _wire(mm.timesync_reply(1000, 42))
    assert (rep.tc1, rep.ts1) == (1000, 42)


def test_statustext_is_prefixed_and_cut_to_one_chunk():
    _, m = _wire(mm.statustext(mm.SEVERITY["warning"], "x" * 80))
    assert m.severity == mav.MAV_SEVERITY_WARNING
    assert m.text.startswith("PLD: ") and len(m.text) == 50


@pytest.mark.parametrize(
    "text,spec",
    [
        ("/dev/ttyAMA0:921600", ConnectionSpec("serial", "/dev/ttyAMA0", 0, 921600)),
        ("/dev/ttyAMA0,57600", ConnectionSpec("serial", "/dev/ttyAMA0", 0, 57600)),
        ("/dev/ttyUSB0", ConnectionSpec("serial", "/dev/ttyUSB0", 0, 921600)),
        ("serial:/dev/serial0:115200", ConnectionSpec("serial", "/dev/serial0", 0, 115200)),
        ("udpout:127.0.0.1:14550", ConnectionSpec("udpout", "127.0.0.1", 14550)),
        ("udpin:0.0.0.0:14540", ConnectionSpec("udpin", "0.0.0.0", 14540)),
        ("udp:0.0.0.0:14540", ConnectionSpec("udpin", "0.0.0.0", 14540)),
        ("tcp:localhost:5762", ConnectionSpec("tcp", "localhost", 5762)),
    ],
)
def test_connection_strings(text, spec):
    assert parse_connection(text) == spec


def test_connection_pymavlink_args():
    assert parse_connection("/dev/ttyAMA0:921600").pymavlink_args() == ("/dev/ttyAMA0", {"baud": 921600})
    assert parse_connection("tcp:h:5760").pymavlink_args() == ("tcp:h:5760", {})


@pytest.mark.parametrize(
    "text",
    [
        "",
        "localhost:14550",
        "udpout:14550",
        "udpout:h:notaport",
        "tcp:h:70000",
        "/dev/ttyAMA0:fast",
        "bluetooth",
    ],
)
def test_bad_connection_strings_name_the_string(text):
    with pytest.raises(ConfigError, match="connection"):
        parse_connection(text)


def test_timesync_offset_uses_lowest_rtt_and_ignores_foreign_replies():
    ts = TimesyncEstimator()
    assert ts.offset_ns is None and ts.to_remote_us(10) is None
    remote_offset = 5_000_000_000
    ts.sent(1_000)
    assert ts.on_reply(1_000 + 400 + remote_offset, 1_000, 2_000)  # rtt 1000, asymmetric
    ts.sent(10_000)
    assert ts.on_reply(10_000 + 100 + remote_offset, 10_000, 10_200)  # rtt 200, symmetric
    assert ts.offset_ns == remote_offset and ts.rtt_ns == 200
    assert not ts.on_reply(123, 999, 1_000)  # not a request of ours
    assert ts.to_remote_us(1_000_000) == (1_000_000 + remote_offset) // 1000
    ts.reset()
    assert ts.offset_ns is None


def test_announcer_sends_state_changes_only_and_rate_limits():
    a = Announcer(min_interval_s=5.0)
    a.update("site", "ok", 6, "site ok")
    assert a.due(0.0) == [(6, "site ok")]
    a.update("site", "ok", 6, "site ok")
    assert a.due(1.0) == []  # no change
    a.update("site", "none", 4, "no site")
    assert a.due(2.0) == []  # too soon
    a.update("site", "ok", 6, "site ok")  # flipped back before it could be sent: nothing to say
    assert a.due(6.0) == []
    a.update("site", "none", 4, "no site")
    assert a.due(7.0) == [(4, "no site")]
    a.update("camera", "lost", 4, "camera lost")
    assert a.due(7.1) == [(4, "camera lost")]  # per key


class _Msg:
    def __init__(self, kind, **kw):
        self._kind = kind
        self.__dict__.update(kw)

    def get_type(self):
        return self._kind


def test_telemetry_keeps_latest_with_times():
    t = Telemetry()
    t.update(_Msg("ATTITUDE", roll=0.1, pitch=0.2, yaw=0.3), 1_000)
    t.update(_Msg("ATTITUDE", roll=0.2, pitch=0.2, yaw=0.3), 2_000)
    assert t.attitude_at(1_100, 500).roll == 0.1
    assert t.attitude_at(10_000, 500) is None
    rng = {"min_distance": 20, "max_distance": 4000}
    t.update(_Msg("DISTANCE_SENSOR", orientation=25, current_distance=1234, **rng), 0)
    t.update(_Msg("GLOBAL_POSITION_INT", relative_alt=20_000), 0)
    assert t.height_m(100, 1_000) == pytest.approx(12.34)  # rangefinder first
    t.update(_Msg("DISTANCE_SENSOR", orientation=0, current_distance=500, **rng), 0)
    assert t.height_m(100, 1_000) == pytest.approx(12.34)  # forward-facing sensor ignored
    assert t.height_m(10_000, 1_000) is None  # stale
    t.update(_Msg("MOUNT_STATUS", pointing_a=-9000, pointing_b=0, pointing_c=1000), 5)
    assert t.gimbal.pitch == pytest.approx(math.radians(-90))
    assert t.gimbal.yaw == pytest.approx(math.radians(10))
    c = math.cos(math.pi / 4)
    t.update(_Msg("GIMBAL_DEVICE_ATTITUDE_STATUS", q=(c, 0.0, -c, 0.0), flags=32), 6)
    assert t.gimbal.pitch == pytest.approx(-math.pi / 2) and not t.gimbal.yaw_earth
    t.clear()
    assert t.attitude is None and t.gimbal is None


@pytest.mark.parametrize(
    "relative_alt_mm,height", [(3, None), (-8, None), (299, None), (301, 0.301), (12_000, 12.0)]
)
def test_relative_altitude_near_the_ground_is_no_height(relative_alt_mm, height):
    """On the ground the relative altitude is noise (SITL: -8..+3 mm): no distance rather than 3 mm,
    which made ArduPilot find the target while landed and lose it when the noise went negative
    (issue 10; the bound is limits.min_height_m)."""
    t = Telemetry()
    t.update(_Msg("GLOBAL_POSITION_INT", relative_alt=relative_alt_mm), 0)
    assert t.height_m(100, 1_000) == (pytest.approx(height) if height else None)


def test_reboot_detector():
    r = RebootDetector(heartbeat_timeout_s=3.0)
    assert not r.on_heartbeat(0.0) and not r.on_heartbeat(1.0)
    assert r.on_heartbeat(5.0)  # came back after a gap
    assert not r.on_time_boot_ms(10_000) and not r.on_time_boot_ms(10_020)
    assert not r.on_time_boot_ms(9_800)  # reordering within tolerance
    assert r.on_time_boot_ms(300)  # boot clock restarted


def _fields(m) -> dict:
    d = m.to_dict()
    d.pop("mavpackettype")
    return {k: (list(v) if isinstance(v, list | tuple) else v) for k, v in d.items()}


def test_landing_target_angle_form_every_field():
    """Golden: the whole message as the autopilot decodes it (no field left to chance)."""
    _, m = _wire(mm.landing_target_angles(123_456, "LOCAL_FRD", 0.25, -0.5, 7.5))
    assert _fields(m) == {
        "time_usec": 123_456, "target_num": 0, "frame": mav.MAV_FRAME_LOCAL_FRD, "angle_x": 0.25,
        "angle_y": -0.5, "distance": 7.5, "size_x": 0.0, "size_y": 0.0, "x": 0.0, "y": 0.0, "z": 0.0,
        "q": [1.0, 0.0, 0.0, 0.0], "type": mav.LANDING_TARGET_TYPE_VISION_OTHER, "position_valid": 0,
    }  # fmt: skip
    assert _wire(mm.landing_target_angles(1, "BODY_FRD", 0.25, 0.5))[1].distance == 0.0  # unknown: 0


def test_landing_target_local_ned_every_field():
    _, m = _wire(mm.landing_target_local_ned(99, (1.5, -2.0, 10.25), 10.5, 0.125, -0.25))
    assert _fields(m) == {
        "time_usec": 99, "target_num": 0, "frame": mav.MAV_FRAME_LOCAL_NED, "angle_x": 0.125,
        "angle_y": -0.25, "distance": 10.5, "size_x": 0.0, "size_y": 0.0, "x": 1.5, "y": -2.0, "z": 10.25,
        "q": [1.0, 0.0, 0.0, 0.0], "type": mav.LANDING_TARGET_TYPE_VISION_OTHER, "position_valid": 1,
    }  # fmt: skip
    _, m = _wire(mm.landing_target_local_ned(99, (0.0, 0.0, 3.0), 3.0))  # only x = y = z = 0 is refused
    assert (m.x, m.y, m.z, m.angle_x, m.angle_y) == (0.0, 0.0, 3.0, 0.0, 0.0)


@pytest.mark.parametrize(
    "bad",
    [
        lambda: mm.landing_target_angles(-5, "BODY_FRD", 0.1, 0.1),
        lambda: mm.landing_target_angles(1, "LOCAL_NED", 0.1, 0.1),
        lambda: mm.landing_target_angles(1, "BODY_FRD", 0.1, math.inf),
        lambda: mm.landing_target_angles(1, "BODY_FRD", 0.1, 0.1, math.nan),
        lambda: mm.landing_target_angles(1, "BODY_FRD", 0.1, 0.1, math.inf),
        lambda: mm.landing_target_local_ned(0, (1.0, 0.0, 0.0), 5.0),
        lambda: mm.landing_target_local_ned(1, (math.nan, 0.0, 0.0), 5.0),
        lambda: mm.landing_target_local_ned(1, (1.0, 0.0, 0.0), -1.0),
        lambda: mm.landing_target_local_ned(1, (1.0, 0.0, 0.0), math.inf),
    ],
)
def test_landing_target_refuses_every_bad_value(bad):
    with pytest.raises(ValueError, match="LANDING_TARGET"):
        bad()


def test_small_positive_values_are_accepted():
    assert mm.landing_target_angles(1, "BODY_FRD", 0.0, 0.0, 0.0).time_usec == 1
    assert mm.landing_target_local_ned(1, (0.0, 0.0, 1e-6), 1e-6).z == 1e-6


def test_heartbeat_and_interval_every_field():
    _, hb = _wire(mm.heartbeat("stopping"))
    assert _fields(hb) == {"type": 18, "autopilot": 8, "base_mode": 0, "custom_mode": 0,
                           "system_status": mav.MAV_STATE_POWEROFF, "mavlink_version": 3}  # fmt: skip
    assert {h: _wire(mm.heartbeat(h))[1].system_status for h in mm.SYSTEM_STATUS} == {
        "starting": mav.MAV_STATE_BOOT, "standby": mav.MAV_STATE_STANDBY, "active": mav.MAV_STATE_ACTIVE,
        "degraded": mav.MAV_STATE_CRITICAL, "stopping": mav.MAV_STATE_POWEROFF,
    }  # fmt: skip
    _, c = _wire(mm.set_message_interval(3, 4, 33, -1))
    assert _fields(c) == {"target_system": 3, "target_component": 4, "command": 511, "confirmation": 0,
                          "param1": 33.0, "param2": -1.0, "param3": 0.0, "param4": 0.0, "param5": 0.0,
                          "param6": 0.0, "param7": 0.0}  # fmt: skip


def test_statustext_exact_text_and_severity():
    _, m = _wire(mm.statustext(mm.SEVERITY["error"], "camera lost"))
    assert (m.severity, m.text) == (mav.MAV_SEVERITY_ERROR, "PLD: camera lost")
    _, m = _wire(mm.statustext(mm.SEVERITY["info"], "é" + "y" * 60))  # non-ASCII is replaced, not fatal
    assert m.text == "PLD: ?" + "y" * 44 and len(m.text) == mm.STATUSTEXT_MAX
    assert mm.SEVERITY == {"critical": 2, "error": 3, "warning": 4, "notice": 5, "info": 6}


TIME = "LANDING_TARGET time_usec must be a positive capture time"


@pytest.mark.parametrize(
    "bad, why",
    [
        (lambda: mm.landing_target_angles(0, "BODY_FRD", 0.1, 0.1), TIME),
        (lambda: mm.landing_target_local_ned(-1, (1.0, 0.0, 0.0), 5.0), TIME),
        (
            lambda: mm.landing_target_angles(1, "BODY_FRD", math.nan, 0.1),
            "LANDING_TARGET angles must be finite",
        ),
        (
            lambda: mm.landing_target_angles(1, "BODY_FRD", 0.1, 0.1, -1.0),
            "LANDING_TARGET distance must be finite and >= 0",
        ),
        (
            lambda: mm.landing_target_local_ned(1, (1.0, 0.0, 0.0), 0.0),
            "LOCAL_NED LANDING_TARGET needs a finite position and a distance > 0",
        ),
        (
            lambda: mm.landing_target_local_ned(1, (0.0, 0.0, 0.0), 5.0),
            "refusing a zero LANDING_TARGET position",
        ),
    ],
)
def test_each_refusal_says_which_value_is_wrong(bad, why):
    """The service logs the builder's refusal as the reason a target was not sent: the whole line
    names the value at fault in the message's own field names."""
    with pytest.raises(ValueError) as exc:
        bad()
    assert str(exc.value) == why


def test_gimbal_flag_values_are_mavlinks():
    """Against pymavlink's generated enum (an independent reference): the values were once 8/64/128,
    which read ArduPilot's vehicle-frame gimbal (flags 44) as earth-referenced and turned every gimbal
    target by the vehicle's heading (found by the tools.sim --gimbal flights)."""
    from payload.mavlink import telemetry as tm

    assert tm.GIMBAL_FLAGS_YAW_LOCK == mav.GIMBAL_DEVICE_FLAGS_YAW_LOCK
    assert tm.GIMBAL_FLAGS_YAW_IN_VEHICLE_FRAME == mav.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME
    assert tm.GIMBAL_FLAGS_YAW_IN_EARTH_FRAME == mav.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME


@pytest.mark.parametrize(
    "flags,earth",
    [
        (44, False),  # ArduPilot MNT1_TYPE 7: roll lock | pitch lock | yaw in vehicle frame
        (92, True),  # roll | pitch | yaw lock | yaw in earth frame
        (mav.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME, True),
        (
            mav.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME | mav.GIMBAL_DEVICE_FLAGS_YAW_LOCK,
            False,
        ),  # frame first
        (mav.GIMBAL_DEVICE_FLAGS_YAW_LOCK, True),  # older gimbals: yaw lock = yaw relative to north
        (mav.GIMBAL_DEVICE_FLAGS_ROLL_LOCK | mav.GIMBAL_DEVICE_FLAGS_PITCH_LOCK, False),  # no yaw lock
    ],
)
def test_gimbal_yaw_reference_from_the_flags(flags, earth):
    t = Telemetry()
    t.update(_Msg("GIMBAL_DEVICE_ATTITUDE_STATUS", q=(1.0, 0.0, 0.0, 0.0), flags=flags), 1)
    assert t.gimbal.yaw_earth is earth
