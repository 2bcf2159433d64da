"""Landing pixel + telemetry -> what goes into LANDING_TARGET (pure; uncertain means no target).

The output frame follows the config: BODY_FRD (default, ArduPilot), LOCAL_FRD (stabilised gimbal on
ArduPilot 4.7 with the yaw fix), PX4 tangents (position_valid=0) or PX4 absolute LOCAL_NED.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from payload import geometry as g
from payload.config import CameraConfig, LimitsConfig, MavlinkConfig
from payload.mavlink.telemetry import Telemetry

ATTITUDE_MATCH_NS = 200_000_000  # an attitude sample must lie within 200 ms of the exposure
TELEMETRY_MAX_AGE_NS = 1_000_000_000
NADIR_MIN_COS = 0.17  # straight down more than 80 degrees off the optical axis: no nadir pixel
CAMERA_AXIS_M = tuple(float(c) for c in g.optical_to_mount((0.0, 0.0, 1.0)))  # the optical axis, mount FRD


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
    limits: LimitsConfig | None = None,
) -> tuple[Target | None, str]:
    """(target, "") or (None, reason) for a landing pixel of a frame captured at `capture_ns`.

    Every input is bounded by `limits`: a vehicle tilted beyond `max_tilt_deg`, a ray further than
    `max_off_axis_deg` from the camera axis or `max_off_nadir_deg` from straight down, or a slant
    range beyond `max_distance_m` give no target (a horizon-pointing gimbal, absurd heights)."""
    lim = limits if limits is not None else LimitsConfig()
    r_m = g.mount_ray_for_pixel(intr, *pixel)
    if not np.all(np.isfinite(r_m)) or _angle_deg(r_m, CAMERA_AXIS_M) > lim.max_off_axis_deg:
        return None, "landing ray outside the camera's usable cone"
    att = telemetry.attitude_at(capture_ns, ATTITUDE_MATCH_NS)
    if att is not None and max(abs(att.roll), abs(att.pitch)) > np.radians(lim.max_tilt_deg):
        return None, "vehicle tilted beyond limits.max_tilt_deg"
    gim = None
    if cam.use_gimbal_attitude:  # the gimbal's pose at the exposure, not the latest one
        gim = telemetry.gimbal_at(capture_ns, int(lim.gimbal_match_ms * 1e6))
    if cam.use_gimbal_attitude and gim is None and (telemetry.gimbal is not None or telemetry.gimbal_seen):
        # a gimbal that has reported is not where the fixed mount says: its pose at the exposure is unknown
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
    down = r_l if r_l is not None else r_b
    if _angle_deg(down, (0.0, 0.0, 1.0)) > lim.max_off_nadir_deg:
        return None, "landing ray too far off nadir"

    distance = 0.0
    height = telemetry.height_m(now_ns, TELEMETRY_MAX_AGE_NS)
    if height is not None and r_l is not None:
        d = g.slant_distance(r_l, height)
        distance = d if np.isfinite(d) else 0.0
    if distance > lim.max_distance_m:
        return None, "target beyond limits.max_distance_m"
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


def nadir_pixel(
    intr: g.Intrinsics,
    cam: CameraConfig,
    telemetry: Telemetry,
    capture_ns: int,
    limits: LimitsConfig | None = None,
) -> tuple[float, float] | None:
    """The pixel that looked straight down at the exposure (it may lie outside the frame), or None.

    It is where the vehicle is over the ground: the landing choice prefers safe ground near it, so
    the target does not swing with the vehicle's tilt (a fixed mount) or run ahead of it (a gimbal
    pitched forward). None without the attitude it needs or when the camera faces away from the
    ground below."""
    lim = limits if limits is not None else LimitsConfig()
    att = telemetry.attitude_at(capture_ns, ATTITUDE_MATCH_NS)
    gim = telemetry.gimbal_at(capture_ns, int(lim.gimbal_match_ms * 1e6)) if cam.use_gimbal_attitude else None
    if gim is not None:  # a stabilised gimbal reports its roll/pitch against the horizon
        down_m = g.local_frd_from_gimbal(gim.roll, gim.pitch, 0.0).T @ np.array([0.0, 0.0, 1.0])
    elif att is not None and not (cam.use_gimbal_attitude and telemetry.gimbal_seen):
        mount = np.radians([cam.mount_roll_deg, cam.mount_pitch_deg, cam.mount_yaw_deg])
        down_b = g.local_frd_to_body((0.0, 0.0, 1.0), att.roll, att.pitch)
        down_m = g.body_from_mount_fixed(*mount).T @ down_b
    else:
        return None
    if not g.mount_to_optical(down_m)[2] > NADIR_MIN_COS:
        return None
    u, v = g.pixel_for_mount_ray(intr, down_m)
    return (float(u), float(v)) if np.isfinite(u) and np.isfinite(v) else None


@dataclass(frozen=True)
class CameraPose:
    """Where the camera was at an exposure: mount FRD -> local NED, and the vehicle's local position."""

    r_nm: np.ndarray
    position: tuple[float, float, float]


def camera_pose(
    cam: CameraConfig, telemetry: Telemetry, capture_ns: int, limits: LimitsConfig | None = None
) -> CameraPose | None:
    """The camera's pose at the exposure: the vehicle's attitude and local position then and, for a
    camera on a gimbal that reports, the gimbal's pose then. None when any of them is unknown."""
    lim = limits if limits is not None else LimitsConfig()
    att = telemetry.attitude_at(capture_ns, ATTITUDE_MATCH_NS)
    pos = telemetry.position_at(capture_ns, ATTITUDE_MATCH_NS)
    if att is None or pos is None:
        return None
    gim = telemetry.gimbal_at(capture_ns, int(lim.gimbal_match_ms * 1e6)) if cam.use_gimbal_attitude else None
    if gim is not None:
        yaw_rel = gim.yaw - att.yaw if gim.yaw_earth else gim.yaw
        r_bm = g.body_from_mount_gimbal(gim.roll, gim.pitch, yaw_rel, att.roll, att.pitch, att.yaw)
    elif cam.use_gimbal_attitude and (telemetry.gimbal is not None or telemetry.gimbal_seen):
        return None  # a gimbal that has reported is not where the fixed mount says
    else:
        mount = np.radians([cam.mount_roll_deg, cam.mount_pitch_deg, cam.mount_yaw_deg])
        r_bm = g.body_from_mount_fixed(*mount)
    return CameraPose(g.rotation_rpy(att.roll, att.pitch, att.yaw) @ r_bm, (pos.north, pos.east, pos.down))


def ground_point(
    pixel: tuple[float, float], intr: g.Intrinsics, pose: CameraPose, height_m: float | None
) -> tuple[float, float, float] | None:
    """The local-NED point that `pixel` saw on flat ground `height_m` below the camera; None without
    a height or for a ray that does not reach the ground."""
    if height_m is None or not height_m > 0:
        return None
    r_n = pose.r_nm @ g.mount_ray_for_pixel(intr, *pixel)
    if not (np.all(np.isfinite(r_n)) and r_n[2] > 1e-6):
        return None
    s = height_m / float(r_n[2])
    n, e, d = pose.position
    return (n + s * float(r_n[0]), e + s * float(r_n[1]), d + height_m)


def pixel_of_ground_point(
    point: tuple[float, float, float], intr: g.Intrinsics, pose: CameraPose
) -> tuple[float, float] | None:
    """Where a local-NED point appears in a frame taken from `pose` (it may lie outside the frame);
    None when it is behind the camera."""
    r_m = pose.r_nm.T @ np.subtract(point, pose.position)
    if not g.mount_to_optical(r_m)[2] > 1e-6:
        return None
    u, v = g.pixel_for_mount_ray(intr, r_m)
    return (float(u), float(v)) if np.isfinite(u) and np.isfinite(v) else None


GROUND_GRID = 5  # source pixels per side of the grid a ground homography is fitted to


def ground_homography(intr: g.Intrinsics, pose: CameraPose, height_m: float | None) -> np.ndarray | None:
    """The 3x3 homography from source pixels (u, v, 1) to the flat ground's local (north, east, 1)
    under the camera at `pose`, `height_m` above it: fitted to `ground_point` on a grid over the
    frame (exact for an undistorted camera, a least-squares fit to the lens otherwise). None without
    a height or when some of the frame does not look at the ground (a view reaching the horizon)."""
    if height_m is None or not height_m > 0:
        return None
    us = np.linspace(0.0, intr.width - 1.0, GROUND_GRID)
    vs = np.linspace(0.0, intr.height - 1.0, GROUND_GRID)
    src, dst = [], []
    for v in vs:
        for u in us:
            p = ground_point((float(u), float(v)), intr, pose, height_m)
            if p is None:
                return None
            src.append((u, v))
            dst.append(p[:2])
    h, _ = cv2.findHomography(np.asarray(src, np.float64), np.asarray(dst, np.float64), 0)
    return h if h is not None and np.all(np.isfinite(h)) else None


def _angle_deg(a: np.ndarray | tuple[float, ...], b: np.ndarray | tuple[float, ...]) -> float:
    """Angle between two directions in degrees (180 for a zero or non-finite vector)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    n = float(np.linalg.norm(a) * np.linalg.norm(b))
    if not (n > 0 and np.isfinite(n)):
        return 180.0
    return float(np.degrees(np.arccos(np.clip(float(a @ b) / n, -1.0, 1.0))))


def intrinsics_for(cam: CameraConfig, width: int, height: int) -> g.Intrinsics:
    """Camera intrinsics from the config for a source frame of `width` x `height`."""
    return g.make_intrinsics(
        width,
        height,
        fx=cam.fx,
        fy=cam.fy,
        cx=cam.cx,
        cy=cam.cy,
        hfov_deg=cam.hfov_deg,
        distortion=cam.distortion,
    )
