"""The gimbal variant (`--gimbal`): ArduCopter SITL with a self-stabilising gimbal on its mount driver,
pointed over MAVLink, its reported attitude driving the camera simulator, and what the report says
about it.

The mount is ArduPilot's AP_Mount_Servo driver as BrushlessPWM (MNT1_TYPE 7) on servo outputs 9-11
(SERVOn_FUNCTION 8/7/6 = mount roll/pitch/yaw, as ArduPilot's own autotests set a servo mount up):
a gimbal that stabilises itself, to which the driver outputs the horizon-referenced target. The
driver reports GIMBAL_DEVICE_ATTITUDE_STATUS from the autopilot's component with the flags
ROLL_LOCK | PITCH_LOCK | YAW_IN_VEHICLE_FRAME (measured: 44) and the quaternion of that target, as
MAVLink defines the message (measured over 474 samples with the vehicle tilted 5-28 degrees: read
horizon-referenced, the camera axis is 0.00 degrees from nadir). The gimbal has no feedback: what is
reported is what is commanded, and the simulated camera has exactly that attitude (an ideal gimbal).

Not used, and why:
- MNT1_TYPE 1 (plain servos that ArduPilot stabilises itself): its driver reports the servo angles,
  i.e. relative to the vehicle body, under the same horizon-referenced flags (the same measurement:
  read relative to the body the axis is 0.2 degrees (median) from nadir, read as MAVLink says 9.7).
  A payload reading it as MAVLink defines it is off by the vehicle's tilt; and what the camera sees
  depends on the servo gimbal's axis order, which the report (a ZYX quaternion) does not give.
- SITL's `--gimbal`: it simulates the old Solo MAVLink gimbal, which (by ArduPilot's source,
  SIM_SoloGimbal.h `target_port = 5762`; not tried) connects to TCP 5762 (SERIAL1, payload's
  companion port) whatever the instance number (`-I N`), so it would take payload's port on
  instance 0 and another harness's on any other.
- MOUNT_STATUS: this ArduPilot does not send it ('No ap_message for mavlink id (158)').
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from .camera import Pose
from .vehicle import GimbalSample, gimbal_pitch_deg

# SITL defaults of the mount (set at boot: MNT1_TYPE needs a reboot to change)
ARDUPILOT_GIMBAL_PARAMS = {
    "MNT1_TYPE": 7,  # BrushlessPWM: a self-stabilising gimbal driven with horizon-referenced angles
    "MNT1_DEFLT_MODE": 2,  # MAVLink targeting: the harness commands the angles
    "MNT1_PITCH_MIN": -135,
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
        "frames": sorted({s.frame for s in sel}),
    }
