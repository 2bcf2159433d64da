"""Capture sources and thread, health numbers and status file, sd_notify, target solving."""

from __future__ import annotations

import json
import math
import os
import socket
import threading
import time
from collections import deque

import numpy as np
import pytest

from payload import geometry as g
from payload.config import CameraConfig, MavlinkConfig
from payload.mavlink.telemetry import Gimbal, Position, Scalar, Telemetry
from payload.service import health as hl
from payload.service import sdnotify
from payload.service.capture import CaptureThread, OpenCVSource, describe_source, open_source
from payload.service.targeting import intrinsics_for, solve_target
from tests.fakes.service import SwitchableSource
from tests.fakes.video import write_static_video as write_video


@pytest.mark.parametrize(
    "text,kind",
    [
        ("0", "index"),
        ("/dev/video0", "device"),
        ("rtsp://cam/stream", "url"),
        ("picamera2", "picamera2"),
        ("v4l2src device=/dev/video0 ! videoconvert ! appsink", "gstreamer"),
        ("flight.mp4", "file"),
    ],
)
def test_describe_source(text, kind):
    assert describe_source(text) == kind


def test_video_file_source_paces_and_loops(tmp_path):
    path = write_video(tmp_path / "v.avi", frames=4, fps=40.0)
    src = OpenCVSource(str(path), loop=True)
    t0 = time.monotonic()
    frames = [src.read() for _ in range(10)]
    src.close()
    assert all(f is not None and f.shape == (240, 320, 3) for f in frames)  # looped past 4 frames
    assert time.monotonic() - t0 >= 8 / 40.0  # paced at the file's rate


def test_missing_sources_name_themselves(tmp_path):
    with pytest.raises(OSError, match=r"nope\.mp4"):
        open_source(str(tmp_path / "nope.mp4"))
    with pytest.raises(OSError, match="/dev/video99"):
        open_source("/dev/video99")


def test_capture_thread_reopens_with_back_off_and_stamps_frames():
    states, frames = [], []
    attempts = []
    src = SwitchableSource(fps=100)

    def opener():
        attempts.append(time.monotonic())
        if len(attempts) < 3:
            raise OSError("camera /dev/video0 cannot be opened")
        src.alive = True
        return src

    cap = CaptureThread(
        "/dev/video0", frames.append, lambda s, d: states.append((s, d)), opener=opener, backoff_s=(0.05, 0.2)
    )
    cap.start()
    try:
        deadline = time.monotonic() + 5
        while len(frames) < 5 and time.monotonic() < deadline:
            time.sleep(0.01)
        src.alive = False  # camera unplugged
        while sum(s == "open" for s, _ in states) < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        cap.stop()
    kinds = [s for s, _ in states]
    assert kinds[:2] == ["lost", "open"]  # one announcement for the first failures, then open
    assert "lost" in kinds[2:] and kinds.count("open") >= 2
    assert "/dev/video0" in states[0][1]
    assert attempts[1] - attempts[0] >= 0.04
    t = [f.t_ns for f in frames]
    assert t == sorted(t) and [f.index for f in frames[:5]] == list(range(5))


def test_capture_thread_sleeps_when_no_camera():
    calls = []

    def opener():
        calls.append(1)
        raise OSError("no camera")

    cap = CaptureThread("/dev/video0", lambda f: None, lambda s, d: None, opener=opener, backoff_s=(0.1, 0.4))
    cap.start()
    clock = time.pthread_getcpuclockid(cap._thread.ident)  # the capture thread's own CPU clock
    time.sleep(1.0)
    cpu_s = time.clock_gettime(clock)
    cap.stop()
    assert 2 <= len(calls) <= 6  # it retries, with back-off 0.1, 0.2, 0.4, 0.4 ...: no spinning
    assert cpu_s < 0.2  # CPU time, not wall time: holds on a loaded machine too (a spin burns ~1 s)


def test_non_looping_file_ends(tmp_path):
    path = write_video(tmp_path / "v.avi", frames=3, fps=100.0)
    states = []
    done = threading.Event()

    def on_state(s, d):
        states.append(s)
        if s == "ended":
            done.set()

    cap = CaptureThread(str(path), lambda f: None, on_state)
    cap.start()
    assert done.wait(5)
    cap.stop()
    assert states == ["open", "ended"]


def test_rates_and_percentiles():
    d = deque([0.0, 0.1, 0.2, 0.3, 0.4])
    assert hl.rate_hz(d, 0.4) == pytest.approx(10.0)
    assert hl.percentile([], 50) is None
    vals = list(range(1, 101))
    assert hl.percentile(vals, 50) in (50, 51) and hl.percentile(vals, 99) == 99


def test_health_snapshot_and_status_file(tmp_path):
    h = hl.Health(started=0.0)
    for i in range(11):
        h.on_capture(i * 0.1)
    h.on_processed(1.0, 10.0)
    h.on_processed(1.1, 20.0)
    for ms in (5.0, 7.0, 100.0):
        h.on_sent(ms)
    s = h.snapshot(now=1.0, pi={"soc_temp_c": 51.2})
    assert s["capture_fps"] == pytest.approx(10.0) and s["inference_ms"] == pytest.approx(11.0)
    assert s["latency_ms_p50"] == 7.0 and s["latency_ms_p99"] == 100.0
    line = hl.status_line(s)
    assert "soc=51.2C" in line and "\n" not in line
    path = tmp_path / "status.json"
    hl.write_status_file(path, s)
    assert json.loads(path.read_text())["targets_sent"] == 3
    assert list(tmp_path.iterdir()) == [path]


def test_pi_readers(tmp_path):
    (tmp_path / "temp").write_text("48312\n")
    assert hl.read_soc_temp_c(tmp_path / "temp") == 48.3
    assert hl.read_soc_temp_c(tmp_path / "missing") is None
    assert hl.parse_throttled("throttled=0x50005\n") == 0x50005
    assert hl.throttle_flags(0x50005) == [
        "under-voltage",
        "throttled",
        "under-voltage-occurred",
        "throttled-occurred",
    ]
    assert hl.parse_throttled("error") is None


def test_sd_notify_datagrams(tmp_path):
    path = str(tmp_path / "notify.sock")
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as srv:
        srv.bind(path)
        srv.settimeout(2)
        assert sdnotify.notify("READY=1", {"NOTIFY_SOCKET": path})
        assert srv.recv(100) == b"READY=1"
        assert sdnotify.notify("WATCHDOG=1", {"NOTIFY_SOCKET": path})
        assert srv.recv(100) == b"WATCHDOG=1"
    assert not sdnotify.notify("READY=1", {})
    assert not sdnotify.notify("READY=1", {"NOTIFY_SOCKET": str(tmp_path / "gone")})
    assert sdnotify.watchdog_interval_s({"WATCHDOG_USEC": "4000000"}) == 2.0
    assert sdnotify.watchdog_interval_s({"WATCHDOG_USEC": "4000000", "WATCHDOG_PID": str(os.getpid())}) == 2.0
    assert sdnotify.watchdog_interval_s({"WATCHDOG_USEC": "4000000", "WATCHDOG_PID": "1"}) is None
    assert sdnotify.watchdog_interval_s({}) is None


# --- targeting ---------------------------------------------------------------------------------
CAM = CameraConfig(hfov_deg=60.0)
NOW = 10_000_000_000


def _telemetry(att=(0.0, 0.0, 0.0), height=10.0, gimbal=None, pos=None):
    t = Telemetry()
    if att is not None:
        t.update(
            type(
                "M", (), {"get_type": lambda s: "ATTITUDE", "roll": att[0], "pitch": att[1], "yaw": att[2]}
            )(),
            NOW,
        )
    if height is not None:
        t.rangefinder = Scalar(height, NOW)
    t.gimbal = gimbal
    t.local_position = pos
    return t


def test_target_body_frd_straight_down_with_distance():
    intr = intrinsics_for(CAM, 320, 240)
    u, v = 230.0, 75.0
    tgt, why = solve_target((u, v), intr, CAM, MavlinkConfig(), _telemetry(), NOW, NOW)
    assert why == "" and tgt.frame == "BODY_FRD" and tgt.form == "angles"
    assert tgt.angle_x == pytest.approx(math.atan((u - 160) / intr.fx), abs=1e-12)
    assert tgt.angle_y == pytest.approx(math.atan2(-(120 - v) / intr.fy, 1.0), abs=1e-12)
    r = g.ray_from_angles(tgt.angle_x, tgt.angle_y)
    assert tgt.distance == pytest.approx(10.0 * np.linalg.norm(r) / r[2])


def test_target_without_attitude_body_frd_still_works_but_local_frd_does_not():
    intr = intrinsics_for(CAM, 320, 240)
    tgt, _ = solve_target((200.0, 100.0), intr, CAM, MavlinkConfig(), _telemetry(att=None), NOW, NOW)
    assert tgt is not None and tgt.distance == 0.0  # unknown range: 0, the FC uses its rangefinder
    tgt, why = solve_target(
        (200.0, 100.0), intr, CAM, MavlinkConfig(frame="LOCAL_FRD"), _telemetry(att=None), NOW, NOW
    )
    assert tgt is None and "attitude" in why


def test_target_tilted_vehicle_local_frd_levels_the_ray():
    intr = intrinsics_for(CAM, 320, 240)
    tel = _telemetry(att=(0.1, -0.05, 1.0))
    body, _ = solve_target((160.0, 120.0), intr, CAM, MavlinkConfig(), tel, NOW, NOW)
    local, _ = solve_target((160.0, 120.0), intr, CAM, MavlinkConfig(frame="LOCAL_FRD"), tel, NOW, NOW)
    assert body.angle_x == pytest.approx(0.0, abs=1e-12)  # camera axis is body down
    r_l = g.body_to_local_frd([0, 0, 1], 0.1, -0.05)
    assert (local.angle_x, local.angle_y) == pytest.approx(g.angles_from_ray(r_l), abs=1e-12)
    assert local.frame == "LOCAL_FRD"


def test_target_gimbal_horizon_referenced_on_tilted_vehicle():
    intr = intrinsics_for(CAM, 320, 240)
    gim = Gimbal(0.0, -math.pi / 2, 0.0, False, NOW)
    tel = _telemetry(att=(0.2, 0.1, 0.5), gimbal=gim)
    tgt, _ = solve_target((160.0, 120.0), intr, CAM, MavlinkConfig(), tel, NOW, NOW)
    # the gimbal looks earth-down; in the tilted body that ray is NED down rotated into the body
    expect = g.angles_from_ray(g.ned_to_body([0, 0, 1], 0.2, 0.1, 0.5))
    assert (tgt.angle_x, tgt.angle_y) == pytest.approx(expect, abs=1e-12)
    assert tgt.distance == pytest.approx(10.0)
    no_att = _telemetry(att=None, gimbal=gim)
    tgt, why = solve_target((160.0, 120.0), intr, CAM, MavlinkConfig(), no_att, NOW, NOW)
    assert tgt is None and "attitude" in why  # BODY_FRD of a stabilised gimbal needs the vehicle attitude


def test_target_px4_forms():
    intr = intrinsics_for(CAM, 320, 240)
    tel = _telemetry(pos=Position(5.0, -3.0, -10.0, NOW))
    tan, _ = solve_target((230.0, 75.0), intr, CAM, MavlinkConfig(px4_mode="tangents"), tel, NOW, NOW)
    assert tan.form == "tangents"
    assert (tan.angle_x, tan.angle_y) == pytest.approx(((230 - 160) / intr.fx, -(120 - 75) / intr.fy))
    ned, _ = solve_target((160.0, 120.0), intr, CAM, MavlinkConfig(px4_mode="local_ned"), tel, NOW, NOW)
    assert ned.form == "local_ned" and ned.position == pytest.approx((5.0, -3.0, 0.0))
    no_pos = _telemetry()
    tgt, why = solve_target((160.0, 120.0), intr, CAM, MavlinkConfig(px4_mode="local_ned"), no_pos, NOW, NOW)
    assert tgt is None and "position" in why


def test_target_above_horizon_is_refused():
    cam = CameraConfig(hfov_deg=60.0, mount_pitch_deg=0.0)  # forward-looking camera
    intr = intrinsics_for(cam, 320, 240)
    tgt, why = solve_target((160.0, 10.0), intr, cam, MavlinkConfig(), _telemetry(), NOW, NOW)
    assert tgt is None and "below" in why


def test_stale_telemetry_is_not_used():
    """Each stale input on its own (the windows' edges are in test_targeting.py)."""
    intr = intrinsics_for(CAM, 320, 240)
    later = NOW + 5_000_000_000
    tel = _telemetry()  # attitude matched to an exposure at NOW; the rangefinder read at NOW
    tgt, why = solve_target((200.0, 100.0), intr, CAM, MavlinkConfig(), tel, NOW, later)  # sent 5 s later
    assert why == "" and tgt.distance == 0.0  # the rangefinder is 5 s old by now
    fresh = solve_target((200.0, 100.0), intr, CAM, MavlinkConfig(), tel, NOW, NOW)[0]
    assert fresh.distance > 10.0  # the same rangefinder, fresh: used
    old_attitude = _telemetry(height=None)  # attitude 5 s before the exposure: LOCAL_FRD cannot level
    local = MavlinkConfig(frame="LOCAL_FRD")
    tgt, why = solve_target((200.0, 100.0), intr, CAM, local, old_attitude, later, later)
    assert tgt is None and "attitude" in why
    assert solve_target((200.0, 100.0), intr, CAM, local, old_attitude, NOW, NOW)[0] is not None
