"""Issue 11: plausible telemetry, plausible targets, the open risks; each test failed on the old code.

- a valid rangefinder gone quiet is not replaced by the relative altitude (over a roof: wrong range);
- the gimbal pose used is the one at the exposure, and none when no sample lies near it;
- absurd heights (relative_alt = INT32_MAX) are not heights; a horizon-pointing gimbal gives no target;
- camera.latency_ms moves the capture time back;
- HEARTBEAT is not ACTIVE while no frame is judged.
"""

from __future__ import annotations

import math
import time
from types import SimpleNamespace

import numpy as np
import pytest

from payload.config import CameraConfig, LimitsConfig, MavlinkConfig, load_config
from payload.mavlink.telemetry import Scalar, Telemetry
from payload.service.app import Service
from payload.service.capture import Frame
from payload.service.targeting import intrinsics_for, solve_target
from tests.fakes.service import META, LatchedLink

NOW = 10_000_000_000
MS = 1_000_000
CAM = CameraConfig(hfov_deg=60.0)
INTR = intrinsics_for(CAM, 320, 240)


def _msg(kind: str, **fields):
    return SimpleNamespace(get_type=lambda: kind, **fields)


def _level(tel: Telemetry, t: int = NOW) -> None:
    tel.update(_msg("ATTITUDE", roll=0.0, pitch=0.0, yaw=0.0), t)


def _quat_pitch(deg: float) -> tuple[float, float, float, float]:
    half = math.radians(deg) / 2
    return (math.cos(half), 0.0, math.sin(half), 0.0)


def test_a_valid_rangefinder_gone_quiet_is_not_replaced_by_the_relative_altitude():
    tel = Telemetry()
    tel.update(
        _msg(
            "DISTANCE_SENSOR",
            orientation=25,
            min_distance=20,
            max_distance=4000,
            current_distance=400,
            signal_quality=100,
        ),
        NOW - 3000 * MS,
    )  # 4 m over a roof, 3 s ago
    tel.update(_msg("GLOBAL_POSITION_INT", relative_alt=12_000), NOW)  # 12 m above home
    assert tel.height_m(NOW, 1000 * MS) is None  # unknown (distance 0: ArduPilot uses its own), not 12 m
    fresh = Telemetry()
    fresh.update(_msg("GLOBAL_POSITION_INT", relative_alt=12_000), NOW)
    assert fresh.height_m(NOW, 1000 * MS) == pytest.approx(12.0)  # no rangefinder at all: the flat guess


def test_the_gimbal_pose_at_the_exposure_is_used_not_the_latest():
    tel = Telemetry()
    _level(tel)
    tel.rangefinder = Scalar(10.0, NOW)
    tel.update(_msg("GIMBAL_DEVICE_ATTITUDE_STATUS", q=_quat_pitch(-90.0), flags=32), NOW)  # at the exposure
    tel.update(_msg("GIMBAL_DEVICE_ATTITUDE_STATUS", q=_quat_pitch(-60.0), flags=32), NOW + 300 * MS)
    tgt, why = solve_target((160.0, 120.0), INTR, CAM, MavlinkConfig(), tel, NOW, NOW + 300 * MS)
    assert tgt is not None, why
    assert tgt.angle_y == pytest.approx(0.0, abs=1e-9)  # straight down, as at the exposure (not -30 deg)


def test_no_gimbal_sample_near_the_exposure_means_no_target():
    tel = Telemetry()
    _level(tel)
    tel.rangefinder = Scalar(10.0, NOW)
    tel.update(_msg("GIMBAL_DEVICE_ATTITUDE_STATUS", q=_quat_pitch(-90.0), flags=32), NOW - 400 * MS)
    tgt, why = solve_target((160.0, 120.0), INTR, CAM, MavlinkConfig(), tel, NOW, NOW)
    assert tgt is None and "gimbal" in why


def test_an_absurd_relative_altitude_is_not_a_height():
    tel = Telemetry()
    tel.update(_msg("GLOBAL_POSITION_INT", relative_alt=2**31 - 1), NOW)  # INT32_MAX mm: 2,147 km
    assert tel.height_m(NOW, 1000 * MS) is None
    _level(tel)
    tgt, _ = solve_target((160.0, 120.0), INTR, CAM, MavlinkConfig(), tel, NOW, NOW)
    assert tgt is not None and tgt.distance == 0.0  # unknown range, not 2,147,486 m


def test_a_horizon_pointing_gimbal_gives_no_target():
    tel = Telemetry()
    _level(tel)
    tel.rangefinder = Scalar(10.0, NOW)
    tel.update(_msg("GIMBAL_DEVICE_ATTITUDE_STATUS", q=_quat_pitch(-5.0), flags=32), NOW)
    tgt, why = solve_target((160.0, 230.0), INTR, CAM, MavlinkConfig(), tel, NOW, NOW)
    assert tgt is None and ("nadir" in why or "below" in why), why


@pytest.mark.parametrize("limit,value", [("max_tilt_deg", 0.9), ("max_distance_m", None)])
def test_tilt_and_distance_limits(limit, value):
    tel = Telemetry()
    tel.update(_msg("ATTITUDE", roll=value or 0.0, pitch=0.0, yaw=0.0), NOW)
    tel.rangefinder = Scalar(100.0, NOW)
    lim = LimitsConfig(max_distance_m=50.0)
    tgt, why = solve_target((160.0, 120.0), INTR, CAM, MavlinkConfig(), tel, NOW, NOW, lim)
    assert tgt is None and why


def test_non_finite_telemetry_is_ignored():
    tel = Telemetry()
    tel.update(_msg("ATTITUDE", roll=math.nan, pitch=0.0, yaw=0.0), NOW)
    tel.update(_msg("ATTITUDE", roll=0.0, pitch=math.inf, yaw=0.0), NOW)
    tel.update(_msg("GIMBAL_DEVICE_ATTITUDE_STATUS", q=(math.nan, 0, 0, 0), flags=32), NOW)
    tel.update(_msg("LOCAL_POSITION_NED", x=math.nan, y=0.0, z=-10.0), NOW)
    assert tel.attitude is None and tel.gimbal is None and tel.local_position is None


def _service(**overrides: str) -> Service:
    items = {"camera.hfov_deg": "60", **overrides}
    return Service(load_config(None, list(items.items())), recipes=["unused"], meta=META)


def test_camera_latency_moves_the_capture_time_back():
    svc = _service(**{"camera.latency_ms": "80"})

    class Q:
        def __init__(self):
            self.got = []

        def full(self):
            return False

        def put_nowait(self, item):
            self.got.append(item)

    svc._frames = Q()
    svc._on_frame(Frame(0, None, NOW))
    assert svc._frames.got[0].t_ns == NOW - 80 * MS


def test_heartbeat_is_not_active_while_no_frame_is_judged():
    svc = _service(**{"service.stall_s": "1"})
    svc.health.camera = "open"
    svc.health.processed = 10  # frames come in and reach the decision...
    svc.health.on_decided(time.monotonic() - 5.0, "")  # ...but the last one judged was 5 s ago
    assert svc._system_state() == "degraded"
    svc.health.on_decided(time.monotonic(), "")
    assert svc._system_state() == "active"
    svc.health.on_decided(time.monotonic(), "underexposed")  # rejected frames do not count as judged
    assert svc._system_state() == "active"  # (within stall_s of the last judged one)


def test_capture_latency_estimate_from_a_flashing_screen():
    """The pure part of benchmarks/capture_latency.py on a simulated 30 fps camera 120 ms behind."""
    from benchmarks.capture_latency import estimate_ms, flip_latencies

    period_ns, latency_ns = 33_333_333, 120 * MS
    rng = np.random.default_rng(0)
    flips = [(int(1e9 + i * 0.5e9 + rng.integers(0, period_ns)), bool(i % 2)) for i in range(20)]

    def level(t_exposure: int) -> float:
        before = [w for t, w in flips if t <= t_exposure]
        return 230.0 if before and before[-1] else 20.0

    frames = [(t + latency_ns, level(t)) for t in range(0, int(11.5e9), period_ns)]  # read = exposure + lag
    obs = flip_latencies(flips, frames, 20.0, 230.0)
    assert len(obs) == 20
    assert estimate_ms(obs, period_ns / 1e9) == pytest.approx(120.0, abs=8.0)


def _from(kind: str, sysid: int, compid: int, **fields):
    return SimpleNamespace(
        get_type=lambda: kind,
        get_srcSystem=lambda: sysid,
        get_srcComponent=lambda: compid,
        time_boot_ms=1000,
        **fields,
    )


def test_telemetry_is_taken_only_from_the_component_that_owns_it():
    svc = _service()
    svc.session.link = LatchedLink()
    tel = svc.session.telemetry
    rng = dict(orientation=25, min_distance=20, max_distance=4000, current_distance=800, signal_quality=100)
    gim = dict(q=_quat_pitch(-90.0), flags=32)
    svc.session.handle(_from("DISTANCE_SENSOR", 1, 200, **rng))  # another component of the vehicle
    svc.session.handle(_from("DISTANCE_SENSOR", 7, 1, **rng))  # another system
    svc.session.handle(_from("GIMBAL_DEVICE_ATTITUDE_STATUS", 1, 191, **gim))  # another companion
    svc.session.handle(_from("MOUNT_STATUS", 1, 154, pointing_a=-9000, pointing_b=0, pointing_c=0))
    assert tel.rangefinder is None and tel.gimbal is None
    svc.session.handle(_from("DISTANCE_SENSOR", 1, 1, **rng))  # the autopilot's own
    svc.session.handle(_from("GIMBAL_DEVICE_ATTITUDE_STATUS", 1, 154, **gim))  # the gimbal device
    assert tel.rangefinder is not None and tel.rangefinder.value == pytest.approx(8.0)
    assert tel.gimbal is not None
