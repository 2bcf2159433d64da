"""The gimbal variant (`--gimbal`): ArduCopter SITL with a stabilised servo mount, pointed down over
MAVLink, its reported attitude driving the camera simulator, and what the report says about it.

Why a servo mount and not SITL's `--gimbal`: that option simulates the old Solo MAVLink gimbal, which
connects to TCP 5762 (SERIAL1, payload's companion port) whatever the instance number (`-I N`), so
it would take payload's port on instance 0 and another harness's on any other. ArduPilot's own
autotests configure a servo mount as below (MNT1_TYPE 1, SERVOn_FUNCTION 6/7/8 = mount yaw/pitch/roll);
its driver stabilises roll and pitch against the vehicle's attitude and reports its attitude as
GIMBAL_DEVICE_ATTITUDE_STATUS from the autopilot's component (flags ROLL_LOCK | PITCH_LOCK |
YAW_IN_VEHICLE_FRAME). A servo mount has no feedback: what it reports is the attitude it commands,
which the simulated camera then has exactly (ideal servos). MOUNT_STATUS is not sent by this
ArduPilot ('No ap_message for mavlink id (158)').
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from .camera import Pose
from .vehicle import GimbalSample, gimbal_pitch_deg

# SITL parameters of the servo mount (set as defaults at boot: MNT1_TYPE needs a reboot to change)
ARDUPILOT_GIMBAL_PARAMS = {
    "MNT1_TYPE": 1,  # servo
    "MNT1_DEFLT_MODE": 2,  # MAVLink targeting: the harness commands the angles
    "MNT1_PITCH_MIN": -135,  # travel beyond nadir, so a vehicle pitched nose-up still gets -90 (no clamp)
    "MNT1_PITCH_MAX": 45,
    "SERVO9_FUNCTION": 8,  # mount roll
    "SERVO10_FUNCTION": 7,  # mount pitch (tilt)
    "SERVO11_FUNCTION": 6,  # mount yaw (pan)
}


def gimbal_pose_fn(pose_fn: Callable[[], Pose | None]) -> Callable[[], Pose | None]:
    """The camera's pose source for a gimbal: no frame until the gimbal has reported (the simulator
    never renders a gimbal camera from the fixed mount)."""

    def pose() -> Pose | None:
        p = pose_fn()
        return p if p is not None and p.gimbal_q is not None else None

    return pose


def gimbal_stats(samples: Sequence[GimbalSample], t_from: float = 0.0, t_to: float = float("inf")) -> dict:
    """Count, rate, largest gap and pitch (degrees) of the gimbal reports received in [t_from, t_to]."""
    sel = [s for s in samples if t_from <= s.t <= t_to]
    if not sel:
        return {"count": 0, "rate_hz": 0.0, "max_gap_s": None, "pitch_deg_min": None, "pitch_deg_max": None}
    t = np.array([s.t for s in sel])
    pitch = np.array([gimbal_pitch_deg(s.q) for s in sel])
    span = float(t[-1] - t[0])
    return {
        "count": len(sel),
        "rate_hz": round((len(sel) - 1) / span, 2) if span > 0 else 0.0,
        "max_gap_s": round(float(np.diff(t).max()), 3) if len(t) > 1 else None,
        "pitch_deg_min": round(float(pitch.min()), 2),
        "pitch_deg_median": round(float(np.median(pitch)), 2),
        "pitch_deg_max": round(float(pitch.max()), 2),
        "yaw_earth": any(s.yaw_earth for s in sel),
    }
