"""A hostile peer posing as the autopilot (loopback, bounded): no target outside the limits, no crash.

Beside the simulated autopilot's normal stream, for a few seconds: garbage bytes, NaN/inf attitudes,
relative_alt = INT32_MAX, rangefinder spoofed from another component, a horizon-pointing gimbal
quaternion, messages from another system, wild TIMESYNC. The fake model calls the bright box safe;
the camera sees a bright (safe) box. Also: a camera that goes black never gives a target.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np

from payload.config import LimitsConfig
from tests.fakes.autopilot import mav
from tests.fakes.service import SwitchableSource
from tests.fakes.video import scene
from tests.service.svc_harness import make_config, running

LIM = LimitsConfig()


def _hostile(fc, stop: threading.Event, gimbal: dict) -> None:
    rng = np.random.default_rng(5)
    while not stop.is_set():
        half = math.radians(gimbal["pitch_deg"]) / 2
        gimbal_q = (math.cos(half), 0.0, math.sin(half), 0.0)
        t = fc.boot_ms()
        with fc._lock:
            try:
                fc.conn.write(bytes(rng.integers(0, 256, 64, dtype=np.uint8)))  # garbage on the wire
                fc.conn.write(b"\xfd\x09\x00\x00\x00\x01\x01\x1e\x00\x00" + b"\x00" * 5)  # a truncated frame
            except OSError:
                pass
        fc._send(mav.MAVLink_attitude_message(t, math.nan, math.inf, 0.0, 0, 0, 0))
        fc._send(mav.MAVLink_global_position_int_message(t, 0, 0, 0, 2**31 - 1, 0, 0, 0, 0))
        fc._send_as(mav.MAVLink_distance_sensor_message(t, 20, 60000, 60000, 0, 0, 25, 0), 200)  # spoofed
        fc._send_as(mav.MAVLink_gimbal_device_attitude_status_message(0, 0, t, 64, gimbal_q, 0, 0, 0, 0), 154)
        fc._send_as(
            mav.MAVLink_gimbal_device_attitude_status_message(
                0, 0, t, 64, (math.nan, 0.0, 0.0, 0.0), 0, 0, 0, 0
            ),
            154,
        )
        fc._send(mav.MAVLink_timesync_message(2**62, 12345))  # a wild reply to nothing
        fc._send(mav.MAVLink_timesync_message(0, -(2**62)))  # a wild request
        saved = fc.conn.mav.srcSystem
        with fc._lock:
            fc.conn.mav.srcSystem = 7  # another system posing as a vehicle
            try:
                fc.conn.mav.send(mav.MAVLink_attitude_message(t, 1.2, -1.2, 0.0, 0, 0, 0))
            except OSError:
                pass
            finally:
                fc.conn.mav.srcSystem = saved
        time.sleep(0.02)


def _check_targets(lts) -> None:
    for r in lts:
        m = r.msg
        assert all(math.isfinite(v) for v in (m.angle_x, m.angle_y, m.distance))
        assert 0.0 <= m.distance <= LIM.max_distance_m
        off_nadir = math.degrees(math.atan(math.hypot(math.tan(m.angle_x), math.tan(m.angle_y))))
        assert off_nadir <= LIM.max_off_nadir_deg + 1e-6


def test_hostile_peer_never_gets_a_target_outside_the_limits(fc):
    """Its only heights are absurd (no rangefinder reading, relative_alt INT32_MAX) and its gimbal
    first looks 20 deg below the horizon (70 deg off nadir), then straight down."""
    fc.height_m = 0.0  # the simulated autopilot's own rangefinder and altitude read 0: not heights
    cam = SwitchableSource(fps=20)
    stop = threading.Event()
    gimbal = {"pitch_deg": -20.0}
    with running(make_config(fc.port), source=cam) as svc:
        fc.wait_for("HEARTBEAT", count=1, timeout=5)
        th = threading.Thread(target=_hostile, args=(fc, stop, gimbal), daemon=True)
        t0 = time.monotonic()
        th.start()
        time.sleep(2.5)
        t1 = time.monotonic()
        gimbal["pitch_deg"] = -90.0
        time.sleep(2.5)
        stop.set()
        th.join(2)
        assert svc._loop is not None and not svc._stop.is_set()
    _check_targets(fc.of_type("LANDING_TARGET", since=t0))
    down = fc.of_type("LANDING_TARGET", since=t1 + 0.5)
    assert len(down) >= 5  # with a plausible gimbal pose the service still works: range unknown (0)
    assert all(r.msg.distance == 0.0 for r in down)
    hb = fc.of_type("HEARTBEAT", since=t0)
    assert len(hb) >= 3 and max(np.diff([h.t for h in hb])) < 2.0  # heartbeat kept under the attack


def test_a_camera_that_goes_black_never_gives_a_target_live(fc):
    """The all-safe-where-bright model on a black frame: without the gate the fake's black is unsafe
    anyway, so the camera shows a white frame (the fake calls it safe everywhere) and a frozen one."""
    cam = SwitchableSource(fps=20)
    with running(make_config(fc.port), source=cam) as svc:
        assert len(fc.wait_for("LANDING_TARGET", count=5, timeout=10)) >= 5
        white = np.full((240, 320, 3), 255, np.uint8)
        cam.read = lambda: (time.sleep(0.05), white)[1]  # over-exposed: the fake model says all safe
        t_switch = time.monotonic()
        time.sleep(2.5)
        late = fc.of_type("LANDING_TARGET", since=t_switch + 0.35)
        assert not late, f"{len(late)} targets from white frames"
        assert svc.health.frame_gate == "overexposed" and svc.health.gate_rejected > 10
        warn = fc.wait_for("STATUSTEXT", since=t_switch, cond=lambda m: "frame rejected" in m.text, timeout=3)
        assert warn and warn[0].msg.severity == 4
        assert (
            len(
                fc.of_type(
                    "STATUSTEXT",
                    since=t_switch,
                )
            )
            <= 3
        )  # once per state change, not per frame
        hb = fc.wait_for("HEARTBEAT", since=t_switch + 2.2, timeout=3)
        assert hb and hb[-1].msg.system_status == 5  # CRITICAL: no frame judged for stall_s


def test_uniform_damaged_and_frozen_camera_frames_never_give_a_target_live(fc):
    """Bright uniform, half-decoded (bright fill) and frozen frames: the fake model calls bright
    pixels safe, so only the frame gate stands between them and a LANDING_TARGET."""
    cam = SwitchableSource(fps=20)
    frozen = scene(frame=1)
    damaged = scene(frame=2)
    damaged[80:] = 230  # the rest of the frame never decoded: a flat bright fill
    phases = [("uniform", np.full((240, 320, 3), 200, np.uint8)), ("damaged", damaged), ("frozen", frozen)]
    with running(make_config(fc.port), source=cam) as svc:
        assert len(fc.wait_for("LANDING_TARGET", count=5, timeout=10)) >= 5
        for name, img in phases:
            cam.read = lambda img=img: (time.sleep(0.05), img)[1]
            t0 = time.monotonic()
            time.sleep(2.0)
            grace = 1.0 + 0.35 if name == "frozen" else 0.35  # frozen: only after frame_gate.frozen_s
            # by capture time (time_usec: our monotonic clock), not arrival: on a loaded machine a
            # frame captured before the picture froze may still be in flight after the grace
            late = [
                r for r in fc.of_type("LANDING_TARGET", since=t0) if r.msg.time_usec >= (t0 + grace) * 1e6
            ]
            assert not late, f"{len(late)} targets from {name} frames"
            assert svc.health.frame_gate != "ok", name
