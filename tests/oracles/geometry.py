"""An independent oracle for LANDING_TARGET geometry: closed-form pinhole + scipy rotations.

Nothing here calls `payload.geometry`. The conventions are taken from the spec
(shared/specs/mavlink-precision-landing.md §2): optical x right / y down / z forward; mount FRD
= (boresight, right, down); attitudes are Tait-Bryan ZYX, R = Rz(yaw) Ry(pitch) Rx(roll), which is
scipy's intrinsic "ZYX" sequence; body FRD; LOCAL_FRD keeps the vehicle heading and drops its roll and
pitch; ArduPilot's angles are (atan2(r_y, r_z), atan2(-r_x, r_z)), PX4's tangents (r_y/r_z, -r_x/r_z).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation


def attitude(roll: float, pitch: float, yaw: float) -> Rotation:
    """The rotation of a frame with this roll/pitch/yaw (radians), mapping its vectors to the parent."""
    return Rotation.from_euler("ZYX", [yaw, pitch, roll])


def mount_ray(u: float, v: float, fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """Pinhole ray of pixel (u, v) in the mount frame (boresight, right, down)."""
    right, down = (u - cx) / fx, (v - cy) / fy
    return np.array([1.0, right, down])


def earth_ray(r_m: np.ndarray, gimbal_rpy: tuple[float, float, float], vehicle_yaw: float,
              yaw_earth: bool) -> np.ndarray:  # fmt: skip
    """NED ray of a horizon-stabilised gimbal: its yaw is the heading itself (earth) or relative to
    the vehicle's heading (composed as a rotation about down, not added as numbers)."""
    roll, pitch, yaw = gimbal_rpy
    gimbal = attitude(roll, pitch, yaw)
    if not yaw_earth:
        gimbal = Rotation.from_euler("Z", vehicle_yaw) * gimbal
    return gimbal.apply(r_m)


def body_from_earth(r_n: np.ndarray, vehicle_rpy: tuple[float, float, float]) -> np.ndarray:
    return attitude(*vehicle_rpy).inv().apply(r_n)


def local_frd_from_earth(r_n: np.ndarray, vehicle_yaw: float) -> np.ndarray:
    """LOCAL_FRD: the earth ray turned by minus the vehicle's heading (levelled, heading-aligned)."""
    return Rotation.from_euler("Z", -vehicle_yaw).apply(r_n)


def body_from_fixed_mount(r_m: np.ndarray, mount_rpy: tuple[float, float, float]) -> np.ndarray:
    return attitude(*mount_rpy).apply(r_m)


def ardupilot_angles(r: np.ndarray) -> tuple[float, float]:
    x, y, z = r
    return math.atan2(y, z), math.atan2(-x, z)


def px4_tangents(r: np.ndarray) -> tuple[float, float]:
    x, y, z = r
    return y / z, -x / z


def ardupilot_los(angle_x: float, angle_y: float) -> np.ndarray:
    """The line of sight ArduPilot rebuilds from the angles it received (AC_PrecLand)."""
    v = np.array([-math.tan(angle_y), math.tan(angle_x), 1.0])
    return v / np.linalg.norm(v)


def ground_point(position_ned: tuple[float, float, float], r_n: np.ndarray, height: float) -> np.ndarray:
    """Where the ray from the vehicle meets flat ground `height` below it (local NED)."""
    return np.asarray(position_ned, dtype=float) + r_n * (height / r_n[2])


def gimbal_quaternion_wxyz(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """GIMBAL_DEVICE_ATTITUDE_STATUS.q (w, x, y, z) of a gimbal attitude."""
    x, y, z, w = attitude(roll, pitch, yaw).as_quat()
    return float(w), float(x), float(y), float(z)


def mount_pixel(r_m: np.ndarray, fx: float, fy: float, cx: float, cy: float) -> tuple[float, float]:
    """Inverse of `mount_ray`: the pixel a mount-frame direction (boresight > 0) projects to."""
    return cx + fx * r_m[1] / r_m[0], cy + fy * r_m[2] / r_m[0]
