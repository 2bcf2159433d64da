"""Pure builders of the MAVLink 2 messages the payload sends (common/ardupilotmega dialect, v2 module).

The builders never talk to a link; `payload.mavlink.link.MavLink.send` packs them. Using the v2 dialect
module directly means the LANDING_TARGET extension fields always exist (the v1 module drops them).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from pymavlink.dialects.v20 import ardupilotmega as mav

COMPID_ONBOARD_COMPUTER = mav.MAV_COMP_ID_ONBOARD_COMPUTER  # 191
FRAMES = {
    "BODY_FRD": mav.MAV_FRAME_BODY_FRD,
    "LOCAL_FRD": mav.MAV_FRAME_LOCAL_FRD,
    "LOCAL_NED": mav.MAV_FRAME_LOCAL_NED,
}
STATUSTEXT_MAX = 50
STATUS_PREFIX = "PLD: "

# Telemetry the geometry needs, requested with MAV_CMD_SET_MESSAGE_INTERVAL.
TELEMETRY_MESSAGES = (
    mav.MAVLINK_MSG_ID_ATTITUDE,
    mav.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS,
    mav.MAVLINK_MSG_ID_MOUNT_STATUS,
    mav.MAVLINK_MSG_ID_DISTANCE_SENSOR,
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED,  # the pose a held target is projected with; PX4's LOCAL_NED
)

# Service health -> HEARTBEAT.system_status.
SYSTEM_STATUS = {
    "starting": mav.MAV_STATE_BOOT,
    "standby": mav.MAV_STATE_STANDBY,  # running, nothing to process (no camera yet)
    "active": mav.MAV_STATE_ACTIVE,
    "degraded": mav.MAV_STATE_CRITICAL,  # camera lost or inference down
    "stopping": mav.MAV_STATE_POWEROFF,
}


def heartbeat(health: str) -> mav.MAVLink_heartbeat_message:
    """1 Hz HEARTBEAT of an onboard controller (type 18, autopilot INVALID), status from `health`."""
    return mav.MAVLink_heartbeat_message(
        type=mav.MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot=mav.MAV_AUTOPILOT_INVALID,
        base_mode=0,
        custom_mode=0,
        system_status=SYSTEM_STATUS[health],
        mavlink_version=3,
    )


def _check_time(time_usec: int) -> int:
    t = int(time_usec)
    if t <= 0:
        raise ValueError("LANDING_TARGET time_usec must be a positive capture time")
    return t


def landing_target_angles(
    time_usec: int, frame: str, angle_x: float, angle_y: float, distance: float = 0.0
) -> mav.MAVLink_landing_target_message:
    """LANDING_TARGET with position_valid=0: the ArduPilot angle form (BODY_FRD/LOCAL_FRD) or, with PX4's
    tangents in angle_x/angle_y, the irlock form. `distance` is the slant range, 0 when unknown.
    """
    if frame not in ("BODY_FRD", "LOCAL_FRD"):
        raise ValueError(f"angle-form LANDING_TARGET frame {frame!r} must be BODY_FRD or LOCAL_FRD")
    if not (math.isfinite(angle_x) and math.isfinite(angle_y)):
        raise ValueError("LANDING_TARGET angles must be finite")
    if not (math.isfinite(distance) and distance >= 0):
        raise ValueError("LANDING_TARGET distance must be finite and >= 0")
    return mav.MAVLink_landing_target_message(
        time_usec=_check_time(time_usec),
        target_num=0,
        frame=FRAMES[frame],
        angle_x=float(angle_x),
        angle_y=float(angle_y),
        distance=float(distance),
        size_x=0.0,
        size_y=0.0,
        x=0.0,
        y=0.0,
        z=0.0,
        q=(1.0, 0.0, 0.0, 0.0),
        type=mav.LANDING_TARGET_TYPE_VISION_OTHER,
        position_valid=0,
    )


def landing_target_local_ned(
    time_usec: int, position: Sequence[float], distance: float, angle_x: float = 0.0, angle_y: float = 0.0
) -> mav.MAVLink_landing_target_message:
    """PX4's absolute form: position_valid=1, frame LOCAL_NED, x/y/z the target's local NED position."""
    x, y, z = (float(c) for c in position)
    if not all(math.isfinite(c) for c in (x, y, z, distance)) or distance <= 0:
        raise ValueError("LOCAL_NED LANDING_TARGET needs a finite position and a distance > 0")
    if x == 0.0 and y == 0.0 and z == 0.0:
        raise ValueError("refusing a zero LANDING_TARGET position")
    return mav.MAVLink_landing_target_message(
        time_usec=_check_time(time_usec),
        target_num=0,
        frame=mav.MAV_FRAME_LOCAL_NED,
        angle_x=float(angle_x),
        angle_y=float(angle_y),
        distance=float(distance),
        size_x=0.0,
        size_y=0.0,
        x=x,
        y=y,
        z=z,
        q=(1.0, 0.0, 0.0, 0.0),
        type=mav.LANDING_TARGET_TYPE_VISION_OTHER,
        position_valid=1,
    )


def set_message_interval(
    target_system: int, target_component: int, message_id: int, interval_us: float
) -> mav.MAVLink_command_long_message:
    """COMMAND_LONG MAV_CMD_SET_MESSAGE_INTERVAL (param1 message id, param2 interval in us, -1 off)."""
    return mav.MAVLink_command_long_message(
        target_system,
        target_component,
        mav.MAV_CMD_SET_MESSAGE_INTERVAL,
        0,
        float(message_id),
        float(interval_us),
        0,
        0,
        0,
        0,
        0,
    )


def timesync_request(now_ns: int) -> mav.MAVLink_timesync_message:
    """A TIMESYNC request: tc1 = 0, ts1 = our clock in ns."""
    return mav.MAVLink_timesync_message(tc1=0, ts1=int(now_ns))


def timesync_reply(now_ns: int, ts1: int) -> mav.MAVLink_timesync_message:
    """The answer to a peer's request: our clock in tc1, their ts1 mirrored."""
    return mav.MAVLink_timesync_message(tc1=int(now_ns), ts1=int(ts1))


def statustext(severity: int, text: str) -> mav.MAVLink_statustext_message:
    """STATUSTEXT prefixed 'PLD: ', cut to the 50 characters of one chunk."""
    body = (STATUS_PREFIX + text)[:STATUSTEXT_MAX]
    return mav.MAVLink_statustext_message(severity=int(severity), text=body.encode("ascii", "replace"))


SEVERITY = {
    "critical": mav.MAV_SEVERITY_CRITICAL,
    "error": mav.MAV_SEVERITY_ERROR,
    "warning": mav.MAV_SEVERITY_WARNING,
    "notice": mav.MAV_SEVERITY_NOTICE,
    "info": mav.MAV_SEVERITY_INFO,
}
