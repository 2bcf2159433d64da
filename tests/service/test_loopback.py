"""SITL-style loopback: the service against a simulated pymavlink autopilot on 127.0.0.1.

The scene is dark (unsafe) except one bright box; the fake backend calls bright pixels safe, so the
landing pixel is the box centre, (230, 75) in a 320x240 frame with HFOV 60 deg (fx = 277.1 px).
Angle tolerance 1.5 deg (about 7 px: the pixel is chosen on a 64x64 mask, 3.75 source px per cell).
Expected angles come from `tests.oracles.geometry` (closed-form pinhole + scipy rotations), never from the
product's own geometry. No assertion here is a wall-clock rate or latency (those are in
benchmarks/service.py): a loaded machine may slow the loop down, never make it wrong.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from payload.mavlink.messages import TELEMETRY_MESSAGES
from tests.fakes.service import FakeRecipe, SwitchableSource
from tests.fakes.video import SAFE_BOX
from tests.fakes.video import write_static_video as write_video
from tests.oracles import geometry as oracle
from tests.service.svc_harness import make_config, running

TOL = math.radians(1.5)
HEARTBEAT_TIMEOUT_S = 3.0  # a peer silent this long is gone (app.HEARTBEAT_TIMEOUT_S, RebootDetector)
U = (SAFE_BOX[0] + SAFE_BOX[2]) / 2
V = (SAFE_BOX[1] + SAFE_BOX[3]) / 2


FX = 160.0 / math.tan(math.radians(30.0))
R_M = oracle.mount_ray(U, V, FX, FX, 160.0, 120.0)
DOWN = (0.0, math.radians(-90), 0.0)


def expected_angles():
    return oracle.ardupilot_angles(oracle.body_from_fixed_mount(R_M, DOWN))


def _gaps(items):
    t = [r.t for r in items]
    return np.diff(t) if len(t) > 1 else np.array([])


def test_landing_target_stream_from_a_video(fc, tmp_path):
    video = write_video(tmp_path / "scene.avi", frames=60, fps=20.0)
    cfg = make_config(
        fc.port, camera__source=video, camera__loop="true", service__status_file=tmp_path / "status.json"
    )
    with running(cfg) as svc:
        got = fc.wait_for("LANDING_TARGET", count=40, timeout=30)
        assert len(got) >= 40, f"only {len(got)} LANDING_TARGET"
        t_start = got[10].t
        fc.wait_for("LANDING_TARGET", count=20, since=t_start + 1e-6, timeout=30)
        snap_sent = svc.health.targets_sent
        processed = svc.health.processed
    lts = fc.of_type("LANDING_TARGET", since=t_start)
    assert len(lts) >= 20 and snap_sent <= processed  # at most one target per processed frame
    ax, ay = expected_angles()
    for r in lts:
        m = r.msg
        assert r.raw[0] == 0xFD  # MAVLink 2 framing
        assert (m.get_srcSystem(), m.get_srcComponent()) == (1, 191)
        assert m.frame == 12 and m.position_valid == 0  # BODY_FRD, angle form
        assert abs(m.angle_x - ax) < TOL and abs(m.angle_y - ay) < TOL
        assert m.angle_x > 0 and m.angle_y < 0  # right of and above the image centre
        if m.distance:  # 0 = unknown: the fake autopilot's rangefinder went stale (a starved thread)
            assert m.distance == pytest.approx(12.0 / math.cos(math.hypot(m.angle_x, m.angle_y)), rel=0.02)
    assert any(r.msg.distance > 0 for r in lts)  # the height is used when it is fresh
    # time_usec is the frame's capture time on the companion's monotonic clock (the same process clock
    # as the simulated FC's arrival stamps here): never from the future, and advancing in whole frame
    # periods. (The 250 ms age limit at sending is tested on a controlled clock in test_service_safety;
    # the arrival latency here depends on the machine's load and is a benchmark.)
    synced = list(lts)
    assert len(synced) >= 10
    for r in synced:
        assert r.msg.time_usec <= r.t * 1e6  # captured before it arrived
    steps = np.diff([r.msg.time_usec for r in synced])
    assert np.all(steps > 0)  # strictly increasing: one message per captured frame, never a repeat
    # (how many frames a loaded machine drops, and how evenly they are paced, is benchmark material)
    # identity, telemetry requests and TIMESYNC answers
    hb = fc.of_type("HEARTBEAT")
    assert hb and all((h.msg.type, h.msg.autopilot, h.msg.get_srcComponent()) == (18, 8, 191) for h in hb)
    assert hb[-2].msg.system_status == 4  # ACTIVE while running
    assert hb[-1].msg.system_status == 7  # POWEROFF: the goodbye heartbeat at stop
    asked = {int(r.msg.param1) for r in fc.of_type("COMMAND_LONG") if r.msg.command == 511}
    assert set(TELEMETRY_MESSAGES) <= asked
    assert any(r.msg.tc1 > 0 for r in fc.of_type("TIMESYNC"))  # we answered its requests
    assert any(r.msg.tc1 == 0 for r in fc.of_type("TIMESYNC"))  # and sent our own
    texts = [r.msg.text for r in fc.of_type("STATUSTEXT")]
    assert "PLD: landing site found" in texts
    assert snap_sent >= len(lts)
    status = (tmp_path / "status.json").read_text()
    assert '"link": "up"' in status and '"backend": "fake"' in status


def test_unsafe_scene_stops_messages(fc):
    cam = SwitchableSource(fps=20)
    with running(make_config(fc.port), source=cam) as svc:
        assert len(fc.wait_for("LANDING_TARGET", count=10, timeout=60)) >= 10
        cam.set_safe(False)
        t_switch_ns = cam.switched_ns
        t_switch = time.monotonic()
        warn = fc.wait_for("STATUSTEXT", since=t_switch, cond=lambda m: "no safe" in m.text, timeout=30)
        processed = svc.health.processed
        deadline = time.monotonic() + 30
        while svc.health.processed < processed + 10 and time.monotonic() < deadline:
            time.sleep(0.05)  # ten more unsafe frames decided
        assert svc.health.processed >= processed + 10
        after = fc.of_type("LANDING_TARGET", since=t_switch)
        # no target of a frame captured after the switch (time_usec is the capture time): judged by
        # capture time, not arrival time, so a slow machine cannot break it. One frame may race the
        # switch (read safe, stamped just after it); a service that kept sending would send many.
        late = [r.msg.time_usec - t_switch_ns // 1000 for r in after if r.msg.time_usec > t_switch_ns // 1000]
        assert len(late) <= 1, late
        assert warn and warn[0].msg.severity == 4  # WARNING
        cam.set_safe(True)  # and back: sending resumes
        t_back = time.monotonic()
        assert fc.wait_for("LANDING_TARGET", count=5, since=t_back, timeout=30)


def test_autopilot_reboot_rerequests_rates(fc):
    cam = SwitchableSource(fps=20)
    with running(make_config(fc.port), source=cam):
        fc.wait_for("LANDING_TARGET", count=5, timeout=30)
        first = fc.wait_for("COMMAND_LONG", count=len(TELEMETRY_MESSAGES), cond=lambda m: m.command == 511)
        assert len(first) >= len(TELEMETRY_MESSAGES)
        time.sleep(0.3)
        t_reboot = time.monotonic()
        fc.reboot()  # time_boot_ms restarts from 0
        again = fc.wait_for(
            "COMMAND_LONG",
            count=len(TELEMETRY_MESSAGES),
            since=t_reboot,
            timeout=30,
            cond=lambda m: m.command == 511,
        )
        assert {int(r.msg.param1) for r in again} >= set(TELEMETRY_MESSAGES)
        got = fc.wait_for("LANDING_TARGET", count=5, since=t_reboot + 0.2, timeout=30)
        assert len(got) >= 5
        # the autopilot's clock restarted, ours did not: timestamps stay on the one monotonic clock
        late = fc.wait_for("LANDING_TARGET", count=5, since=time.monotonic() + 1.5, timeout=30)
        assert late and all(r.msg.time_usec <= r.t * 1e6 for r in late)
        assert min(r.msg.time_usec for r in late) > max(r.msg.time_usec for r in got)


def test_link_drop_and_return_resumes_sending(fc):
    cam = SwitchableSource(fps=20)
    with running(make_config(fc.port), source=cam) as svc:
        fc.wait_for("LANDING_TARGET", count=5, timeout=30)
        fc.drop_link(4.0)  # blocks while the autopilot is gone (heartbeat timeout is 3 s)
        sent_during = svc.health.targets_sent
        assert svc.session.link_up() is False
        t_back = time.monotonic()
        got = fc.wait_for("LANDING_TARGET", count=5, since=t_back, timeout=30)
        assert len(got) >= 5
        again = fc.of_type("COMMAND_LONG", since=t_back)
        assert any(r.msg.command == 511 for r in again)  # heartbeat gap: rates re-requested
        assert svc.health.targets_sent > sent_during


def test_backend_crash_restarts_while_heartbeats_continue(fc, tmp_path):
    cam = SwitchableSource(fps=20)
    recipe = FakeRecipe(mode="crash_once", after=20, marker=str(tmp_path / "crashed"))
    with running(make_config(fc.port), source=cam, recipes=[recipe]) as svc:
        fc.wait_for("LANDING_TARGET", count=5, timeout=30)
        deadline = time.monotonic() + 30
        while not (tmp_path / "crashed").exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        t_crash = time.monotonic()
        got = fc.wait_for("LANDING_TARGET", count=5, since=t_crash + 0.5, timeout=30)
        assert len(got) >= 5
        assert svc.supervisor.restarts == 1 and svc.supervisor.generation == 2
    hb = fc.of_type("HEARTBEAT", since=t_crash - 2)
    # 1 Hz heartbeats go on through the restart: no gap reaches the 3 s after which a peer (and our
    # own RebootDetector) calls the other side gone; a loaded machine may stretch single periods
    assert len(hb) >= 3 and _gaps(hb).max() < HEARTBEAT_TIMEOUT_S


def test_repeated_backend_crashes_fall_back_and_announce(fc):
    cam = SwitchableSource(fps=20)
    recipes = [FakeRecipe(label="edgetpu", mode="crash", after=1), FakeRecipe(label="litert")]
    with running(make_config(fc.port, model__max_restarts=2), source=cam, recipes=recipes) as svc:
        got = fc.wait_for("LANDING_TARGET", count=5, timeout=60)  # returns as soon as 5 arrived
        assert len(got) >= 5
        assert svc.health.backend == "litert"
        text = fc.wait_for("STATUSTEXT", cond=lambda m: "fallback to litert" in m.text, timeout=30)
        assert text and text[0].msg.severity == 3  # ERROR: a real fault
    hb = fc.of_type("HEARTBEAT")
    assert _gaps(hb).max() < HEARTBEAT_TIMEOUT_S


def test_stuck_backend_is_restarted_by_the_watchdog(fc, tmp_path):
    cam = SwitchableSource(fps=20)
    recipe = FakeRecipe(mode="hang_once", after=10, marker=str(tmp_path / "hung"))
    with running(make_config(fc.port, model__watchdog_s=0.5), source=cam, recipes=[recipe]) as svc:
        fc.wait_for("LANDING_TARGET", count=5, timeout=30)
        deadline = time.monotonic() + 30
        while not (tmp_path / "hung").exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        t_hang = time.monotonic()
        assert len(fc.wait_for("LANDING_TARGET", count=5, since=t_hang + 0.6, timeout=30)) >= 5
        assert svc.supervisor.restarts == 1


def test_targets_older_than_the_limit_are_never_sent(fc):
    """With a 1 ms limit every target is stale by the time it reaches the link: nothing may go out."""
    cam = SwitchableSource(fps=20)
    with running(make_config(fc.port, mavlink__max_target_age_ms=1), source=cam) as svc:
        deadline = time.monotonic() + 30
        while svc.stale_dropped < 10 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert svc.stale_dropped >= 10 and svc.health.processed >= 10
        assert fc.wait_for("HEARTBEAT", timeout=30)  # the link itself is fine
    assert fc.of_type("LANDING_TARGET") == []


def test_stabilised_gimbal_on_a_tilted_vehicle_body_frd(tmp_path):
    """GIMBAL_DEVICE_ATTITUDE_STATUS (pitch -80, horizon-stabilised) plus a tilted, yawed vehicle: the body
    ray must be the earth ray of the gimbal rotated into the body at the vehicle's attitude."""
    from tests.fakes.autopilot import SimAutopilot
    from tests.fakes.service import free_udp_port

    att = (0.12, -0.08, 0.7)
    with SimAutopilot(free_udp_port(), gimbal_pitch_deg=-80.0, attitude=att) as fc:
        cam = SwitchableSource(fps=20)
        with running(make_config(fc.port), source=cam):
            got = fc.wait_for("LANDING_TARGET", count=20, timeout=30)
            time.sleep(0.5)
        lts = fc.of_type("LANDING_TARGET", since=got[10].t)
    r_ned = oracle.earth_ray(R_M, (0.0, math.radians(-80.0), 0.0), att[2], yaw_earth=False)  # yaw follows
    ax, ay = oracle.ardupilot_angles(oracle.body_from_earth(r_ned, att))
    fixed = expected_angles()
    assert abs(ax - fixed[0]) + abs(ay - fixed[1]) > math.radians(5)  # the gimbal really changed it
    for r in lts:
        assert abs(r.msg.angle_x - ax) < TOL and abs(r.msg.angle_y - ay) < TOL
        assert r.msg.distance == pytest.approx(12.0 * np.linalg.norm(r_ned) / r_ned[2], rel=0.03)


def test_px4_tangents_mode(fc):
    cam = SwitchableSource(fps=20)
    with running(make_config(fc.port, mavlink__px4_mode="tangents"), source=cam):
        got = fc.wait_for("LANDING_TARGET", count=10, timeout=30)
    ax, ay = expected_angles()
    for r in got:
        m = r.msg
        assert m.position_valid == 0 and m.frame == 12
        assert abs(math.atan(m.angle_x) - ax) < TOL and abs(math.atan(m.angle_y) - ay) < TOL


def test_a_failing_frame_is_skipped_not_fatal(fc):
    """A decision that raises on some frames costs those frames only; the service keeps sending."""
    from payload.perception.pipeline import Perception

    class Flaky(Perception):
        calls = 0

        def decide(self, *a, **kw):
            Flaky.calls += 1
            if Flaky.calls % 3 == 0:
                raise RuntimeError("bad frame")
            return super().decide(*a, **kw)

    cam = SwitchableSource(fps=20)
    with running(make_config(fc.port), source=cam, perception_factory=Flaky) as svc:
        got = fc.wait_for("LANDING_TARGET", count=15, timeout=30)
        assert len(got) >= 15 and Flaky.calls >= 20
        assert svc._errors.get("decision:RuntimeError", 0) >= 5


def test_camera_loss_keeps_the_link_alive_and_recovers(fc):
    cam = SwitchableSource(fps=20)
    with running(make_config(fc.port), source=cam) as svc:
        fc.wait_for("LANDING_TARGET", count=5, timeout=30)
        cam.alive = False  # unplugged: reads fail, the capture thread reopens with back-off
        t_lost = time.monotonic()
        lost = fc.wait_for("STATUSTEXT", since=t_lost, cond=lambda m: "camera lost" in m.text, timeout=30)
        assert lost and lost[0].msg.severity == 4
        hb = fc.wait_for("HEARTBEAT", since=lost[0].t, cond=lambda m: m.system_status == 5, timeout=30)
        assert hb  # CRITICAL while degraded, still beating
        # nothing captured after the loss is sent (by capture time: frames in flight may still arrive)
        assert all(r.msg.time_usec <= t_lost * 1e6 for r in fc.of_type("LANDING_TARGET", since=t_lost))
        assert svc.health.camera == "lost"
        cam.alive = True
        t_back = time.monotonic()
        assert len(fc.wait_for("LANDING_TARGET", count=5, since=t_back, timeout=30)) >= 5
        ok = fc.wait_for("STATUSTEXT", since=t_back, cond=lambda m: "camera ok" in m.text, timeout=30)
        assert ok and ok[0].msg.severity == 6
