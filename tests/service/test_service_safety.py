"""Safety regressions: stale gimbal, PX4 time base, refused targets, foreign attitude, E2 across restarts."""

from __future__ import annotations

import asyncio
import math
import time
from concurrent.futures import ThreadPoolExecutor
from types import SimpleNamespace

import numpy as np
import pytest

from payload.config import CameraConfig, MavlinkConfig, load_config
from payload.mavlink.telemetry import Gimbal, Scalar, Telemetry
from payload.model.backend import InferenceResult, TensorSpec
from payload.perception.pipeline import Perception
from payload.service.app import Outgoing, Service
from payload.service.capture import Frame
from payload.service.targeting import Target, intrinsics_for, solve_target
from tests.fakes.service import META, SIZE
from tests.fakes.video import scene

NOW = 10_000_000_000
SPEC = TensorSpec("image", (1, SIZE, SIZE, 1), np.dtype(np.uint8), 1.0 / 255.0, 0)


def _service(**overrides: str) -> Service:
    items = {"camera.hfov_deg": "60", "perception.min_clearance_px": "1", **overrides}
    return Service(load_config(None, list(items.items())), recipes=["unused"], meta=META)


def _attitude_msg(src_comp: int = 1, roll: float = 0.0):
    return SimpleNamespace(
        get_type=lambda: "ATTITUDE",
        roll=roll,
        pitch=0.0,
        yaw=0.0,
        time_boot_ms=1000,
        get_srcSystem=lambda: 1,
        get_srcComponent=lambda: src_comp,
    )


def test_a_gimbal_that_went_quiet_gives_no_target_not_the_fixed_mount():
    cam = CameraConfig(hfov_deg=60.0)
    intr = intrinsics_for(cam, 320, 240)
    tel = Telemetry()
    tel.update(_attitude_msg(), NOW)
    tel.rangefinder = Scalar(10.0, NOW)
    tel.gimbal = Gimbal(0.0, math.radians(-60.0), 0.0, False, NOW - 3_000_000_000)  # heard 3 s ago
    tgt, why = solve_target((160.0, 120.0), intr, cam, MavlinkConfig(), tel, NOW, NOW)
    assert tgt is None and "gimbal" in why
    tel.gimbal = Gimbal(0.0, math.radians(-60.0), 0.0, False, NOW)  # fresh again: used
    tgt, _ = solve_target((160.0, 120.0), intr, cam, MavlinkConfig(), tel, NOW, NOW)
    assert tgt is not None and tgt.angle_y == pytest.approx(-math.radians(30.0), abs=1e-9)


def test_px4_local_ned_time_usec_is_our_monotonic_clock_even_with_timesync():
    svc = _service(**{"mavlink.px4_mode": "local_ned"})
    svc.session.timesync.sent(1_000_000_000)
    assert svc.session.timesync.on_reply(50_000_000_000, 1_000_000_000, 1_000_200_000)  # FC clock 49 s ahead
    t_ns = 2_000_000_000
    msg = svc._build_target(
        Outgoing(0, t_ns, Target("local_ned", "LOCAL_NED", 0.0, 0.0, 10.0, (1.0, 2.0, 0.0)))
    )
    assert msg.time_usec == t_ns // 1000  # PX4's sync_stamp adds its own offset to this


class _FakeLink:
    state = "open"
    system_id = 1
    target_component = 1
    latched = True

    def __init__(self) -> None:
        self.sent: list = []

    def send(self, msg) -> bool:
        self.sent.append(msg)
        return True


def test_a_target_the_builders_refuse_is_skipped_and_the_tx_task_keeps_running():
    svc = _service(**{"mavlink.px4_mode": "local_ned"})
    svc.session.link = _FakeLink()

    async def scenario():
        svc._targets = asyncio.Queue(maxsize=1)
        svc.session.reboot.on_heartbeat(time.monotonic())
        task = asyncio.create_task(svc._tx_task())
        zero = Target("local_ned", "LOCAL_NED", 0.0, 0.0, 10.0, (0.0, 0.0, 0.0))  # refused: zero target
        good = Target("local_ned", "LOCAL_NED", 0.0, 0.0, 10.0, (1.0, 0.0, 0.0))
        await svc._targets.put(Outgoing(0, svc.clock_ns(), zero))
        await asyncio.sleep(0.01)
        await svc._targets.put(Outgoing(1, svc.clock_ns(), good))
        await asyncio.sleep(0.01)
        alive = not task.done()
        task.cancel()
        return alive

    assert asyncio.run(scenario())
    assert [m.x for m in svc.session.link.sent] == [1.0]


def test_attitude_from_another_component_is_not_the_vehicle_attitude():
    svc = _service()
    svc.session.link = _FakeLink()
    svc.session.handle(_attitude_msg(src_comp=154, roll=0.7))  # e.g. a MAVLink gimbal reporting itself
    assert svc.session.telemetry.attitude is None
    svc.session.handle(_attitude_msg(src_comp=1, roll=0.1))
    assert svc.session.telemetry.attitude is not None and svc.session.telemetry.attitude.roll == 0.1


def _all_safe_result() -> InferenceResult:
    probs = np.zeros((SIZE, SIZE, 2), np.float32)
    probs[..., 1] = 1.0  # class 1 = safe
    return InferenceResult({}, probs, 1.0)


def test_no_target_until_the_e2_history_is_full():
    svc = _service(**{"perception.e2_history": "3"})
    perception = Perception(META, svc.cfg.perception, SPEC)
    image = scene()
    outs = []
    for i in range(4):
        t_ns = svc.clock_ns()
        outs.append(svc._decide(Frame(i, image, t_ns), _all_safe_result(), perception))
        if i == 0:
            assert "E2" in svc.no_target_reason
    assert [o is None for o in outs] == [True, True, False, False]  # targets once 3 frames are in


class _FakeSupervisor:
    """Generation bumps on every call, as after a worker restart; the input stays the same."""

    def __init__(self) -> None:
        self.generation = 0
        self.input = SPEC

    def ensure(self) -> bool:
        self.generation += 1
        return True

    def infer(self, _x) -> InferenceResult:
        return _all_safe_result()


def test_a_backend_restart_with_the_same_input_keeps_the_e2_history():
    svc = _service()
    svc.supervisor = _FakeSupervisor()
    image = np.zeros((240, 320, 3), np.uint8)

    async def scenario():
        svc._frames = asyncio.Queue(maxsize=1)
        svc._results = asyncio.Queue(maxsize=1)
        pool = ThreadPoolExecutor(1)
        task = asyncio.create_task(svc._inference_task(pool))
        seen = []
        for i in range(3):
            await svc._frames.put(Frame(i, image, svc.clock_ns()))
            _, _, perception = await asyncio.wait_for(svc._results.get(), 5)
            perception.evaluator.history.push(np.zeros((SIZE, SIZE), bool))
            seen.append(perception)
        task.cancel()
        pool.shutdown()
        return seen

    seen = asyncio.run(scenario())
    assert seen[0] is seen[1] is seen[2]  # not rebuilt: the E2 window survives the restart
    assert len(seen[2].evaluator.history) == 3


def _timesync_reply(tc1: int, ts1: int, sysid: int, compid: int):
    return SimpleNamespace(
        get_type=lambda: "TIMESYNC",
        tc1=tc1,
        ts1=ts1,
        get_srcSystem=lambda: sysid,
        get_srcComponent=lambda: compid,
    )


def test_only_the_autopilot_answers_our_timesync():
    svc = _service()
    svc.session.link = _FakeLink()
    ts1 = svc.clock_ns()
    svc.session.timesync.sent(ts1)
    svc.session.handle(_timesync_reply(999_000_000_000, ts1, sysid=255, compid=190))  # a GCS answering it
    assert svc.session.timesync.offset_ns is None
    svc.session.handle(_timesync_reply(5_000_000_000, ts1, sysid=1, compid=1))
    assert svc.session.timesync.offset_ns is not None


def _position_msg(x: float):
    return SimpleNamespace(get_type=lambda: "LOCAL_POSITION_NED", x=x, y=0.0, z=-10.0)


def test_px4_local_ned_target_uses_the_vehicle_position_at_the_exposure():
    cam = CameraConfig(hfov_deg=60.0)
    intr = intrinsics_for(cam, 320, 240)
    tel = Telemetry()
    tel.update(_attitude_msg(), NOW)
    tel.rangefinder = Scalar(10.0, NOW)
    tel.update(_position_msg(2.0), NOW)  # at the exposure
    tel.update(_position_msg(3.5), NOW + 300_000_000)  # 300 ms later, 5 m/s north
    link = MavlinkConfig(px4_mode="local_ned")
    tgt, _ = solve_target((160.0, 120.0), intr, cam, link, tel, NOW, NOW + 300_000_000)
    assert tgt.position == pytest.approx((2.0, 0.0, 0.0), abs=1e-9)  # straight below where it was


def test_after_an_autopilot_reboot_a_known_gimbal_must_report_again_before_targets():
    cam = CameraConfig(hfov_deg=60.0)
    intr = intrinsics_for(cam, 320, 240)
    tel = Telemetry()
    q = (math.cos(math.radians(-30.0)), 0.0, math.sin(math.radians(-30.0)), 0.0)  # pitch -60 deg
    tel.update(SimpleNamespace(get_type=lambda: "GIMBAL_DEVICE_ATTITUDE_STATUS", q=q, flags=32), NOW)
    assert tel.gimbal is not None
    tel.clear()  # reboot or link drop: telemetry forgotten, attitude returns before the gimbal does
    tel.update(_attitude_msg(), NOW)
    tgt, why = solve_target((160.0, 120.0), intr, cam, MavlinkConfig(), tel, NOW, NOW)
    assert tgt is None and "gimbal" in why


def _distance_msg(cm: int, quality: int):
    return SimpleNamespace(
        get_type=lambda: "DISTANCE_SENSOR",
        orientation=25,
        min_distance=20,
        max_distance=4000,
        current_distance=cm,
        signal_quality=quality,
    )


def test_a_rangefinder_reading_flagged_invalid_is_not_a_height():
    tel = Telemetry()
    tel.update(_distance_msg(1200, quality=1), NOW)  # 1 = invalid signal
    assert tel.height_m(NOW, 1_000_000_000) is None
    tel.update(_distance_msg(1200, quality=0), NOW)  # 0 = unknown quality: accepted
    assert tel.height_m(NOW, 1_000_000_000) == pytest.approx(12.0)


@pytest.mark.parametrize(("age_ns", "sent"), [(250_000_000, True), (250_000_001, False)])
def test_a_target_is_sent_up_to_max_target_age_and_never_after(age_ns, sent):
    """mavlink.max_target_age_ms (default 250) at its edge, on a controlled clock: a target exactly
    250 ms old still goes out, one a nanosecond older is dropped and counted."""
    now = 90_000_000_000
    svc = Service(load_config(None, [("camera.hfov_deg", "60")]), recipes=["unused"], meta=META,
                  clock_ns=lambda: now)  # fmt: skip
    assert svc.cfg.mavlink.max_target_age_ms == 250.0  # the documented default
    svc.session.link = _FakeLink()

    async def scenario():
        svc._targets = asyncio.Queue(maxsize=1)
        svc.session.reboot.on_heartbeat(time.monotonic())
        task = asyncio.create_task(svc._tx_task())
        await svc._targets.put(Outgoing(0, now - age_ns, Target("angles", "BODY_FRD", 0.1, -0.1, 10.0)))
        for _ in range(20):
            await asyncio.sleep(0)
        task.cancel()

    asyncio.run(scenario())
    assert len(svc.session.link.sent) == int(sent) and svc.stale_dropped == int(not sent)
    if sent:
        assert svc.session.link.sent[0].time_usec == (now - age_ns) // 1000
