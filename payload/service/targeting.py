"""Landing pixel + telemetry -> what goes into LANDING_TARGET (pure; uncertain means no target).

The output frame follows the config: BODY_FRD (default, ArduPilot), LOCAL_FRD (stabilised gimbal on
ArduPilot 4.7 with the yaw fix), PX4 tangents (position_valid=0) or PX4 absolute LOCAL_NED.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from payload import geometry as g
from payload.config import CameraConfig, MavlinkConfig
from payload.mavlink.telemetry import Telemetry

ATTITUDE_MATCH_NS = 200_000_000  # an attitude sample must lie within 200 ms of the exposure
TELEMETRY_MAX_AGE_NS = 1_000_000_000


@dataclass(frozen=True)
class Target:
    """One encoded target. `form`: "angles" (angle_x/angle_y in `frame`), "tangents" or "local_ned"."""

    form: str
    frame: str
    angle_x: float
    angle_y: float
    distance: float  # slant range in metres, 0 when unknown
    position: tuple[float, float, float] | None = None  # LOCAL_NED form only
    ray_body: tuple[float, float, float] | None = None


def solve_target(
    pixel: tuple[float, float],
    intr: g.Intrinsics,
    cam: CameraConfig,
    link: MavlinkConfig,
    telemetry: Telemetry,
    capture_ns: int,
    now_ns: int,
) -> tuple[Target | None, str]:
    """(target, "") or (None, reason) for a landing pixel of a frame captured at `capture_ns`."""
    r_m = g.mount_ray_for_pixel(intr, *pixel)
    att = telemetry.attitude_at(capture_ns, ATTITUDE_MATCH_NS)
    gim = telemetry.fresh_gimbal(now_ns, TELEMETRY_MAX_AGE_NS) if cam.use_gimbal_attitude else None
    if cam.use_gimbal_attitude and gim is None and (telemetry.gimbal is not None or telemetry.gimbal_seen):
        # a gimbal that has reported is not where the fixed mount says: its old pose is unknown now
        return None, "gimbal attitude is stale"
    local_frd = link.frame == "LOCAL_FRD" and link.px4_mode == "off"

    r_b = r_l = None  # body ray, levelled (yaw-aligned) ray
    if gim is not None:
        yaw_rel = gim.yaw
        if gim.yaw_earth:
            if att is None:
                return None, "gimbal yaw is earth-referenced but no vehicle attitude"
            yaw_rel = gim.yaw - att.yaw
        r_l = g.local_frd_from_gimbal(gim.roll, gim.pitch, yaw_rel) @ r_m
        if att is not None:
            r_b = g.body_from_mount_gimbal(gim.roll, gim.pitch, yaw_rel, att.roll, att.pitch, att.yaw) @ r_m
    else:
        mount = np.radians([cam.mount_roll_deg, cam.mount_pitch_deg, cam.mount_yaw_deg])
        r_bm = g.body_from_mount_fixed(*mount)
        r_b = r_bm @ r_m
        if att is not None:
            r_l = g.body_to_local_frd(r_b, att.roll, att.pitch)

    out = r_l if local_frd else r_b
    if out is None:
        return None, "no vehicle attitude near the exposure time"
    if not out[2] > 1e-6:
        return None, "landing ray does not point below the vehicle"

    distance = 0.0
    height = telemetry.height_m(now_ns, TELEMETRY_MAX_AGE_NS)
    if height is not None and r_l is not None:
        d = g.slant_distance(r_l, height)
        distance = d if np.isfinite(d) else 0.0
    ray_b = tuple(float(c) for c in r_b) if r_b is not None else None

    if link.px4_mode == "local_ned":
        pos = telemetry.position_at(capture_ns, ATTITUDE_MATCH_NS)  # where the vehicle was at the exposure
        if att is None or pos is None or distance <= 0:
            return None, "LOCAL_NED needs attitude, local position and a height"
        r_n = g.unit(g.body_to_ned(r_b, att.roll, att.pitch, att.yaw)) * distance
        xyz = (pos.north + float(r_n[0]), pos.east + float(r_n[1]), pos.down + float(r_n[2]))
        ax, ay = g.angles_from_ray(r_b)
        return Target("local_ned", "LOCAL_NED", ax, ay, distance, xyz, ray_b), ""
    if link.px4_mode == "tangents":
        tx, ty = g.tangents_from_ray(r_b)
        return Target("tangents", "BODY_FRD", tx, ty, distance, None, ray_b), ""
    ax, ay = g.angles_from_ray(out)
    return Target("angles", "LOCAL_FRD" if local_frd else "BODY_FRD", ax, ay, distance, None, ray_b), ""


def intrinsics_for(cam: CameraConfig, width: int, height: int) -> g.Intrinsics:
    """Camera intrinsics from the config for a source frame of `width` x `height`."""
    return g.make_intrinsics(
        width, height, fx=cam.fx, fy=cam.fy, cx=cam.cx, cy=cam.cy, hfov_deg=cam.hfov_deg,
        distortion=cam.distortion,
    )
