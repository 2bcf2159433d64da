"""The live service's decision policy (`payload.service.decision.DecisionPolicy`) as a spec.

Uncertain means no target, each with its own reason: a rejected frame, no landing pixel, an E2
window not yet full, a clearance in metres with no height, or whatever `solve_target` refuses.
Telemetry and STATUSTEXT are the real `Telemetry` and `Announcer`; perception is a stand-in that
returns a chosen `FrameDecision` and records what the policy asked of it.
"""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from payload.config import CameraConfig, Config, PerceptionConfig, load_config
from payload.errors import ConfigError
from payload.mavlink import messages as mm
from payload.mavlink.announce import Announcer
from payload.mavlink.telemetry import Telemetry
from payload.perception.pipeline import FrameDecision
from payload.service.capture import Frame
from payload.service.decision import HEIGHT_MAX_AGE_NS, DecisionPolicy, Outgoing
from payload.service.targeting import intrinsics_for, solve_target

W, H = 320, 240  # not square, so width and height cannot be swapped unnoticed
HFOV = 60.0
FX = (W / 2) / math.tan(math.radians(HFOV) / 2)
T = 50_000_000_000  # capture time of the frame, ns
HEIGHT = 12.0
PIXEL = (200.0, 150.0)
WARNING, INFO = mm.SEVERITY["warning"], mm.SEVERITY["info"]


class StandInPerception:
    """Returns `decision` from `decide` and records the call (what the policy passes in)."""

    def __init__(self, decision: FrameDecision, history_full: bool = True) -> None:
        self.decision = decision
        self.history_full = history_full
        self.calls: list[dict] = []

    def decide(
        self,
        result,
        timestamp,
        frame_shape,
        min_clearance_px=None,
        *,
        ample_clearance_px=None,
        reference_px=None,
        held_px=None,
        ground_view=None,
        reach=None,
        frame=None,
        commit=False,
        hold_share=None,
    ):
        self.calls.append(
            dict(
                result=result,
                timestamp=timestamp,
                shape=frame_shape,
                min_clear=min_clearance_px,
                ample=ample_clearance_px,
                reference=reference_px,
                held=held_px,
                view=ground_view,
                reach=reach,
                frame=frame,
                commit=commit,
                hold_share=hold_share,
            )
        )
        return self.decision


def decision(landing_px=PIXEL, square_safe=True, gate_reason="") -> FrameDecision:
    return FrameDecision(
        index=0,
        timestamp=T / 1e9,
        safe_fraction=1.0,
        square_safe=square_safe,
        safety_prediction=1.0,
        landing_px=landing_px,
        clearance_px=10.0 if landing_px else None,
        unsafe_mask=np.zeros((4, 4), bool),
        gate_reason=gate_reason,
    )


def telemetry(height: float | None = HEIGHT, rx: int = T, roll: float = 0.0) -> Telemetry:
    """A vehicle (level unless `roll`) whose fixed mount looks down, with a rangefinder when `height`."""
    t = Telemetry()
    t.update(mav.MAVLink_attitude_message(0, roll, 0.0, 0.0, 0.0, 0.0, 0.0), rx)
    if height is not None:
        t.update(mav.MAVLink_distance_sensor_message(0, 10, 4000, round(height * 100), 0, 0, 25, 0), rx)
    return t


def config(min_clearance_m: float = 0.0, ample_clearance_m: float = 0.0, **cam) -> Config:
    cam = {"hfov_deg": HFOV, "use_gimbal_attitude": False, **cam}
    perception = PerceptionConfig(min_clearance_m=min_clearance_m, ample_clearance_m=ample_clearance_m)
    return Config(camera=CameraConfig(**cam), perception=perception)


def frame(index: int = 7, w: int = W, h: int = H, t_ns: int = T) -> Frame:
    return Frame(index, np.zeros((h, w, 3), np.uint8), t_ns)


def policy(cfg=None, tel=None) -> DecisionPolicy:
    return DecisionPolicy(cfg or config(), tel or telemetry(), Announcer(min_interval_s=0.0))


def sent(p: DecisionPolicy) -> list[tuple[int, str]]:
    """The STATUSTEXTs the announcer would send now."""
    return p.announcer.due(1e9)


# --- intrinsics ---------------------------------------------------------------------------------


def test_intrinsics_with_no_configured_size_are_those_of_the_frames_received():
    p = policy()
    intr = p.intrinsics_for((H, W, 3))
    assert (intr.width, intr.height) == (W, H)
    assert (intr.fx, intr.fy, intr.cx, intr.cy) == pytest.approx((FX, FX, W / 2, H / 2))


def test_configured_intrinsics_scale_to_the_size_of_the_frames_received():
    """fx/fy/cx/cy are given for 640x480; frames arrive at 320x240: everything halves."""
    p = policy(config(width=640, height=480, fx=500.0, fy=510.0, cx=330.0, cy=250.0))
    intr = p.intrinsics_for((H, W, 3))
    assert (intr.width, intr.height) == (W, H)
    assert (intr.fx, intr.fy, intr.cx, intr.cy) == pytest.approx((250.0, 255.0, 165.0, 125.0))


def test_configured_intrinsics_at_the_received_size_are_used_as_they_are():
    cfg = config(width=W, height=H, fx=300.0, fy=301.0, cx=161.0, cy=119.0)
    intr = policy(cfg).intrinsics_for((H, W))
    assert intr == intrinsics_for(cfg.camera, W, H)


def test_intrinsics_are_cached_per_frame_size():
    p = policy()
    a = p.intrinsics_for((H, W, 3))
    assert p.intrinsics_for((H, W, 3)) is a
    b = p.intrinsics_for((H * 2, W * 2, 3))
    assert (b.width, b.height) == (2 * W, 2 * H)
    assert p.intrinsics_for((H, W, 3)) is a


# --- a target ------------------------------------------------------------------------------------


def test_a_safe_pixel_with_fresh_telemetry_is_sent_as_solve_target_encodes_it():
    cfg, tel = config(), telemetry()
    p = policy(cfg, tel)
    perc = StandInPerception(decision())
    f = frame()
    out = p.decide(f, "the result", perc, T)
    intr = intrinsics_for(cfg.camera, W, H)
    want, _ = solve_target(PIXEL, intr, cfg.camera, cfg.mavlink, tel, T, T, cfg.limits)
    assert out == Outgoing(f.index, T, want)
    assert want is not None and want.distance == pytest.approx(HEIGHT * math.hypot(1, 40 / FX, 30 / FX))
    call = perc.calls[0]
    assert call["result"] == "the result"
    assert call["timestamp"] == T / 1e9  # the capture time, in seconds
    assert call["shape"] == (H, W, 3)
    assert call["frame"] is f.image  # the frame itself reaches the frame gate
    assert call["min_clear"] is None  # no clearance in metres configured
    assert p.no_target_reason == ""
    assert p.square_safe is True and p.gate_reason == ""
    assert sent(p) == [(INFO, "landing site found")]


def test_a_target_after_a_refusal_clears_the_reason():
    p = policy()
    p.decide(frame(), None, StandInPerception(decision(landing_px=None)), T)
    assert p.no_target_reason == "no pixel is safe enough"
    assert p.decide(frame(), None, StandInPerception(decision()), T) is not None
    assert p.no_target_reason == ""
    assert p.announcer.state("site") == "ok"


def test_the_square_verdict_is_the_last_frames():
    p = policy()
    p.decide(frame(), None, StandInPerception(decision(square_safe=False)), T)
    assert p.square_safe is False
    p.decide(frame(), None, StandInPerception(decision(square_safe=True)), T)
    assert p.square_safe is True


# --- clearance in metres -------------------------------------------------------------------------


def test_a_clearance_in_metres_becomes_pixels_from_the_height_and_focal_length():
    p = policy(config(min_clearance_m=3.0))
    perc = StandInPerception(decision())
    assert p.decide(frame(), None, perc, T) is not None
    assert perc.calls[0]["min_clear"] == pytest.approx(3.0 * FX / HEIGHT)


def test_a_clearance_in_metres_uses_the_focal_length_of_the_frames_received():
    p = policy(config(min_clearance_m=3.0, width=2 * W, height=2 * H))
    perc = StandInPerception(decision())
    p.decide(frame(), None, perc, T)
    assert perc.calls[0]["min_clear"] == pytest.approx(3.0 * FX / HEIGHT)  # fx of 320 px, not of 640


def test_an_ample_clearance_in_metres_becomes_pixels_and_without_a_height_stays_the_pixel_setting():
    """The ample clearance only ranks safe pixels (never makes one safe): with no height known the
    target still goes out, chosen with the configured pixel value (None: the pipeline's own)."""
    p = policy(config(ample_clearance_m=4.0))
    perc = StandInPerception(decision())
    assert p.decide(frame(), None, perc, T) is not None
    assert perc.calls[0]["ample"] == pytest.approx(4.0 * FX / HEIGHT)
    assert perc.calls[0]["min_clear"] is None
    p = policy(config(ample_clearance_m=4.0), telemetry(height=None))
    perc = StandInPerception(decision())
    p.decide(frame(), None, perc, T)
    assert perc.calls[0]["ample"] is None


def test_a_clearance_in_metres_with_no_height_is_no_target():
    p = policy(config(min_clearance_m=3.0), telemetry(height=None))
    perc = StandInPerception(decision())
    assert p.decide(frame(), None, perc, T) is None
    assert perc.calls[0]["min_clear"] is None
    assert p.no_target_reason == "min_clearance_m set but no height known"
    assert sent(p) == [(WARNING, "no target: min_clearance_m set but no height known")]
    assert p.announcer.state("site") == "blocked:min_clearance_m set but no height known"


def test_the_height_for_the_clearance_is_at_most_1_s_old():
    assert HEIGHT_MAX_AGE_NS == 1_000_000_000
    p = policy(config(min_clearance_m=3.0), telemetry(rx=T - HEIGHT_MAX_AGE_NS))
    perc = StandInPerception(decision())
    p.decide(frame(), None, perc, T)
    assert perc.calls[0]["min_clear"] == pytest.approx(3.0 * FX / HEIGHT)  # exactly 1 s old: still used
    p = policy(config(min_clearance_m=3.0), telemetry(rx=T - HEIGHT_MAX_AGE_NS - 1))
    perc = StandInPerception(decision())
    assert p.decide(frame(), None, perc, T) is None
    assert perc.calls[0]["min_clear"] is None
    assert p.no_target_reason == "min_clearance_m set but no height known"


def test_with_no_clearance_in_metres_a_missing_height_only_loses_the_distance():
    p = policy(config(min_clearance_m=0.0), telemetry(height=None))
    out = p.decide(frame(), None, StandInPerception(decision()), T)
    assert out is not None and out.target.distance == 0.0


# --- no target, each with its reason -------------------------------------------------------------


def test_no_safe_pixel_is_no_target_and_says_so():
    p = policy()
    assert p.decide(frame(), None, StandInPerception(decision(landing_px=None, square_safe=False)), T) is None
    assert p.no_target_reason == "no pixel is safe enough"
    assert p.square_safe is False
    assert sent(p) == [(WARNING, "no safe landing site")]
    assert p.announcer.state("site") == "none"


def test_an_e2_window_not_yet_full_is_no_target_and_no_warning():
    p = policy()
    assert p.decide(frame(), None, StandInPerception(decision(), history_full=False), T) is None
    assert p.no_target_reason == "E2 history not yet full"
    assert sent(p) == []  # warm-up is not worth a WARNING


def test_a_rejected_frame_is_no_target_announced_once_under_its_own_key():
    p = policy()
    perc = StandInPerception(decision(landing_px=None, square_safe=False, gate_reason="frozen"))
    assert p.decide(frame(), None, perc, T) is None
    assert p.no_target_reason == "frame rejected: frozen"
    assert p.gate_reason == "frozen"
    assert sent(p) == [(WARNING, "frame rejected: frozen")]  # not also "no safe landing site"
    assert p.announcer.state("site") is None
    p.decide(frame(), None, perc, T)
    assert sent(p) == []  # the same state is not sent again


def test_a_rejected_frame_with_a_landing_pixel_is_still_no_target():
    p = policy()
    assert p.decide(frame(), None, StandInPerception(decision(gate_reason="too dark")), T) is None
    assert p.no_target_reason == "frame rejected: too dark"


def test_frames_passing_again_are_announced_but_not_at_start():
    p = policy()
    p.decide(frame(), None, StandInPerception(decision()), T)
    assert p.announcer.state("frame") is None  # nothing about frames while they pass from the start
    assert sent(p) == [(INFO, "landing site found")]
    p.decide(frame(), None, StandInPerception(decision(gate_reason="frozen")), T)
    assert sent(p) == [(WARNING, "frame rejected: frozen")]
    p.decide(frame(), None, StandInPerception(decision()), T)
    assert p.gate_reason == ""
    assert (INFO, "frames ok again") in sent(p)
    p.decide(frame(), None, StandInPerception(decision()), T)
    assert p.announcer.state("frame") == "ok"
    assert sent(p) == []


def test_a_refusal_of_solve_target_is_no_target_with_its_reason():
    """The vehicle is tilted beyond limits.max_tilt_deg: solve_target refuses, and says why."""
    cfg, tel = config(), telemetry(roll=math.radians(80.0))
    p = policy(cfg, tel)
    assert p.decide(frame(), None, StandInPerception(decision()), T) is None
    intr = intrinsics_for(cfg.camera, W, H)
    _, why = solve_target(PIXEL, intr, cfg.camera, cfg.mavlink, tel, T, T, cfg.limits)
    assert why == "vehicle tilted beyond limits.max_tilt_deg"
    assert p.no_target_reason == why
    assert sent(p) == [(WARNING, f"no target: {why}")]
    assert p.announcer.state("site") == f"blocked:{why}"


def test_each_change_of_reason_is_logged_once(caplog):
    p = policy()
    none = StandInPerception(decision(landing_px=None))
    with caplog.at_level(logging.INFO, logger="payload.service"):
        p.decide(frame(), None, none, T)
        p.decide(frame(), None, none, T)
        p.decide(frame(), None, StandInPerception(decision(), history_full=False), T)
    lines = [r.getMessage() for r in caplog.records if r.name == "payload.service"]
    assert lines == [
        "decision: no target: no pixel is safe enough",
        "decision: no target: E2 history not yet full",
    ]


def test_a_fresh_policy_has_decided_nothing():
    p = policy()
    assert p.square_safe is None  # no verdict before the first frame
    assert p.no_target_reason == "" and p.gate_reason == ""


def test_any_positive_clearance_in_metres_is_used():
    p = policy(config(min_clearance_m=0.5))
    perc = StandInPerception(decision())
    p.decide(frame(), None, perc, T)
    assert perc.calls[0]["min_clear"] == pytest.approx(0.5 * FX / HEIGHT)
    p = policy(config(min_clearance_m=0.5), telemetry(height=None))
    assert p.decide(frame(), None, StandInPerception(decision()), T) is None
    assert p.no_target_reason == "min_clearance_m set but no height known"


def test_the_configured_limits_bound_the_target():
    """A 20 deg roll is within the default 45 deg tilt limit, not within a configured 10 deg one."""
    tel = telemetry(roll=math.radians(20.0))
    assert policy(config(), tel).decide(frame(), None, StandInPerception(decision()), T) is not None
    cfg = config()
    cfg.limits.max_tilt_deg = 10.0
    p = policy(cfg, tel)
    assert p.decide(frame(), None, StandInPerception(decision()), T) is None
    assert p.no_target_reason == "vehicle tilted beyond limits.max_tilt_deg"


# --- a sent target is held on the ground ---------------------------------------------------------


def moved(tel: Telemetry, north: float, east: float, rx: int) -> Telemetry:
    """`tel` after the vehicle (level, heading north) moved to (north, east) at `rx`, still HEIGHT up."""
    tel.update(mav.MAVLink_attitude_message(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0), rx)
    tel.update(mav.MAVLink_local_position_ned_message(0, north, east, -HEIGHT, 0.0, 0.0, 0.0), rx)
    tel.update(mav.MAVLink_distance_sensor_message(0, 10, 4000, round(HEIGHT * 100), 0, 0, 25, 0), rx)
    return tel


def test_a_sent_target_is_held_where_it_lies_on_the_ground_as_the_vehicle_moves():
    """A level nadir camera heading north: image up is north, right is east, fx px per metre at
    fx metres. Sent at PIXEL from (0, 0); the vehicle then flies 2 m north and 1 m east: the same
    ground point is 2 m less north and 1 m less east of it, i.e. fx * 2 / HEIGHT px lower and
    fx * 1 / HEIGHT px further left in the new frame."""
    tel = moved(Telemetry(), 0.0, 0.0, T)
    p = policy(tel=tel)
    perc = StandInPerception(decision())
    assert p.decide(frame(t_ns=T), None, perc, T) is not None
    assert perc.calls[0]["held"] is None  # nothing sent yet
    t2 = T + 500_000_000
    moved(tel, 2.0, 1.0, t2)
    p.decide(frame(t_ns=t2), None, perc, t2)
    want = (PIXEL[0] - FX * 1.0 / HEIGHT, PIXEL[1] + FX * 2.0 / HEIGHT)
    assert perc.calls[1]["held"] == pytest.approx(want, abs=1e-6)


def test_a_held_target_expires_after_hold_target_s_and_is_off_at_zero():
    tel = moved(Telemetry(), 0.0, 0.0, T)
    p = policy(tel=tel)
    perc = StandInPerception(decision())
    p.decide(frame(t_ns=T), None, perc, T)
    late = T + int(PerceptionConfig().hold_target_s * 1e9) + 1
    moved(tel, 0.0, 0.0, late)
    p.decide(frame(t_ns=late), None, perc, late)
    assert perc.calls[1]["held"] is None
    cfg = config()
    cfg.perception.hold_target_s = 0.0
    tel = moved(Telemetry(), 0.0, 0.0, T)
    p = policy(cfg, tel)
    perc = StandInPerception(decision())
    for t in (T, T + 100_000_000):
        moved(tel, 0.0, 0.0, t)
        p.decide(frame(t_ns=t), None, perc, t)
    assert [c["held"] for c in perc.calls] == [None, None]


def test_nothing_is_held_without_a_local_position_or_when_no_target_went_out():
    p = policy()  # attitude and height only
    perc = StandInPerception(decision())
    p.decide(frame(), None, perc, T)
    p.decide(frame(), None, perc, T)
    assert perc.calls[1]["held"] is None
    tel = moved(Telemetry(), 0.0, 0.0, T)
    p = policy(tel=tel)
    perc = StandInPerception(decision(landing_px=None))  # no safe pixel: nothing sent, nothing held
    p.decide(frame(), None, perc, T)
    perc.decision = decision()
    p.decide(frame(), None, perc, T)
    assert perc.calls[1]["held"] is None


# --- below the commit height the held site is kept or nothing is sent ------------------------------


def committing(commit_height_m: float) -> DecisionPolicy:
    cfg = config()
    cfg.perception.commit_height_m = commit_height_m
    return policy(cfg, moved(Telemetry(), 0.0, 0.0, T))


def test_below_the_commit_height_the_held_site_is_the_only_candidate_long_after_hold_target_s():
    """HEIGHT 12 m: with a commit height of 15 m, once a target went out, every later frame asks
    perception for the held pixel only (commit), even long after hold_target_s; at 10 m nothing is
    committed and the held target expires as before."""
    for commit_height, want in ((15.0, True), (10.0, False)):
        p = committing(commit_height)
        perc = StandInPerception(decision())
        p.decide(frame(t_ns=T), None, perc, T)
        assert perc.calls[0]["commit"] is False  # nothing held yet: a site is chosen as usual
        late = T + int(10 * PerceptionConfig().hold_target_s * 1e9)
        moved(p.telemetry, 1.0, 0.0, late)
        p.decide(frame(t_ns=late), None, perc, late)
        assert perc.calls[1]["commit"] is want
        assert (perc.calls[1]["held"] is not None) is want


def test_just_above_the_commit_height_a_held_site_needs_the_full_ample_clearance():
    """HEIGHT 12 m: up to COMMIT_BAND times the commit height (10 m: up to 20 m) the held pixel is
    kept only with all of the ample room (hold_share 1); higher up (a commit height of 5 m), or with
    no commit height, with HOLD_SHARE of it; below the commit height it is committed to."""
    from payload.perception.landing import HOLD_SHARE
    from payload.service.decision import COMMIT_BAND

    assert 10.0 < HEIGHT <= COMMIT_BAND * 10.0 and HEIGHT > COMMIT_BAND * 5.0
    for commit_height, share, commit in (
        (10.0, 1.0, False),
        (5.0, HOLD_SHARE, False),
        (0.0, HOLD_SHARE, False),
        (15.0, HOLD_SHARE, True),
    ):
        p = committing(commit_height)
        perc = StandInPerception(decision())
        p.decide(frame(t_ns=T), None, perc, T)
        t2 = T + 100_000_000
        moved(p.telemetry, 0.5, 0.0, t2)
        p.decide(frame(t_ns=t2), None, perc, t2)
        assert perc.calls[1]["held"] is not None
        assert (perc.calls[1]["hold_share"], perc.calls[1]["commit"]) == (share, commit), commit_height


def test_a_point_from_an_earlier_flight_is_not_committed_to():
    """The last target went out more than COMMIT_MAX_AGE_S ago (an earlier landing, or a long search):
    nothing is committed, the usual choice runs, with no held pixel."""
    from payload.service.decision import COMMIT_MAX_AGE_S

    p = committing(15.0)
    perc = StandInPerception(decision())
    p.decide(frame(t_ns=T), None, perc, T)
    later = T + int((COMMIT_MAX_AGE_S + 1) * 1e9)
    moved(p.telemetry, 0.0, 0.0, later)
    p.decide(frame(t_ns=later), None, perc, later)
    assert perc.calls[1]["commit"] is False and perc.calls[1]["held"] is None


def test_a_committed_site_not_seen_safe_is_no_target_and_the_point_is_not_replaced():
    p = committing(15.0)
    perc = StandInPerception(decision())
    p.decide(frame(t_ns=T), None, perc, T)
    held = p._held
    perc.decision = decision(landing_px=None)
    t2 = T + 100_000_000
    moved(p.telemetry, 0.0, 0.0, t2)
    assert p.decide(frame(t_ns=t2), None, perc, t2) is None
    assert p.no_target_reason == "the committed site is not seen safe (below the commit height)"
    assert (p.announcer.state("site") or "").startswith("blocked:")  # said as what it is
    perc.decision = decision(landing_px=(PIXEL[0] + 3, PIXEL[1]))  # the held pixel, re-rounded
    t3 = t2 + 100_000_000
    moved(p.telemetry, 0.0, 0.0, t3)
    assert p.decide(frame(t_ns=t3), None, perc, t3) is not None
    assert p._held == held  # the point chosen higher up stays, no drift by re-projection


def test_commit_height_is_4_m_by_default_0_turns_it_off_and_a_negative_one_is_a_config_error(tmp_path):
    """4 m: the lowest tracking height the README asks the autopilot for (PLND_ALT_MIN, PLD_FAPPR_ALT)."""
    assert PerceptionConfig().commit_height_m == 4.0
    for commit_height, want in ((15.0, [False, True]), (0.0, [False, False])):
        p = committing(commit_height)
        perc = StandInPerception(decision())
        for t in (T, T + 100_000_000):
            moved(p.telemetry, 0.0, 0.0, t)
            p.decide(frame(t_ns=t), None, perc, t)
        assert [c["commit"] for c in perc.calls] == want
    bad = tmp_path / "c.toml"
    bad.write_text("[perception]\ncommit_height_m = -1\n")
    with pytest.raises(ConfigError, match=r"perception\.commit_height_m: -1(\.0)? must be >= 0"):
        load_config(bad)


# --- the E2 window is registered to the ground ---------------------------------------------------


def test_each_frame_goes_to_perception_with_its_view_of_the_ground():
    """A level nadir camera heading north at (2, 1), HEIGHT up: the principal point sees (2, 1) on
    the ground, and a pixel fx px to the right sees 1 m per (fx / HEIGHT) px further east (closed form)."""
    tel = moved(Telemetry(), 2.0, 1.0, T)
    perc = StandInPerception(decision())
    cfg = config()
    cfg.perception.e2_register = True
    policy(cfg, tel).decide(frame(), None, perc, T)
    view = perc.calls[0]["view"]
    cx, cy = W / 2, H / 2  # the spec's principal point
    for (u, v), (north, east) in [
        ((cx, cy), (2.0, 1.0)),
        ((cx + FX, cy), (2.0, 1.0 + HEIGHT)),
        ((cx, cy - FX / 2), (2.0 + HEIGHT / 2, 1.0)),
    ]:
        g = view @ np.array([u, v, 1.0])
        assert g[:2] / g[2] == pytest.approx((north, east), abs=1e-6)


def test_no_view_by_default_nor_without_a_position_nor_with_e2_off():
    views = []
    for cfg_change, tel in [
        ({}, None),  # off by default (docs/sim.md round 12)
        ({"e2_register": True}, telemetry()),  # attitude and height, no local position
        ({"e2_register": True, "e2": False}, None),
    ]:
        cfg = config()
        for key, value in cfg_change.items():
            setattr(cfg.perception, key, value)
        perc = StandInPerception(decision())
        policy(cfg, tel or moved(Telemetry(), 0.0, 0.0, T)).decide(frame(), None, perc, T)
        views.append(perc.calls[0]["view"])
    assert views == [None, None, None]
