"""Pixel -> camera ray -> mount/gimbal -> body FRD -> local frames, and the LANDING_TARGET encodings.

Conventions (docs/service.md, shared/specs/mavlink-precision-landing.md section 2):
- optical frame C (OpenCV): x right, y down, z out of the lens;
- mount frame M (FRD): x boresight, y right, z down, M = P . C;
- attitudes are Tait-Bryan ZYX, R = Rz(yaw) Ry(pitch) Rx(roll), MAVLink signs (pitch -90 deg looks down);
- body B (FRD): x nose, y right, z down; LOCAL_FRD: body yaw kept, roll and pitch removed; NED: earth.
Angles use the exact ray through the intrinsics (never offset/width * FOV). Every function is pure.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

# Optical (x right, y down, z forward) -> mount FRD (x forward, y right, z down).
P_MOUNT_FROM_OPTICAL = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of the source image, with optional OpenCV distortion k1,k2,p1,p2[,k3...]."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    distortion: tuple[float, ...] = ()

    @property
    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def distorted(self) -> bool:
        return any(d != 0.0 for d in self.distortion)


def focal_from_fov(size_px: float, fov_deg: float) -> float:
    """Focal length in pixels for an image `size_px` wide spanning `fov_deg`: (size/2)/tan(fov/2)."""
    if not 0.0 < fov_deg < 180.0:
        raise ValueError(f"field of view {fov_deg} deg must be in (0, 180)")
    return (size_px / 2.0) / math.tan(math.radians(fov_deg) / 2.0)


def make_intrinsics(
    width: int,
    height: int,
    *,
    fx: float = 0.0,
    fy: float = 0.0,
    cx: float = 0.0,
    cy: float = 0.0,
    hfov_deg: float = 0.0,
    vfov_deg: float = 0.0,
    distortion: Sequence[float] = (),
) -> Intrinsics:
    """Intrinsics from calibrated fx/fy/cx/cy, or from the FOV where fx/fy are 0 (square pixels by default).

    cx/cy of 0 mean the image centre ((W-1)/2 would be the pixel-centre convention; we use W/2 like OpenCV
    calibrations of symmetric lenses).
    """
    if width <= 0 or height <= 0:
        raise ValueError(f"image size {width}x{height} must be positive")
    if fx <= 0:
        if hfov_deg <= 0:
            raise ValueError("need fx or hfov_deg")
        fx = focal_from_fov(width, hfov_deg)
    if fy <= 0:
        fy = focal_from_fov(height, vfov_deg) if vfov_deg > 0 else fx
    if len(distortion) not in (0, 4, 5, 8, 12, 14):
        raise ValueError(f"distortion needs 4, 5, 8, 12 or 14 coefficients, got {len(distortion)}")
    return Intrinsics(
        fx=float(fx),
        fy=float(fy),
        cx=float(cx) if cx > 0 else width / 2.0,
        cy=float(cy) if cy > 0 else height / 2.0,
        width=int(width),
        height=int(height),
        distortion=tuple(float(d) for d in distortion),
    )


def scale_intrinsics(intr: Intrinsics, width: int, height: int) -> Intrinsics:
    """The same camera at another resolution (focal lengths and centre scale with the image)."""
    sx, sy = width / intr.width, height / intr.height
    return Intrinsics(intr.fx * sx, intr.fy * sy, intr.cx * sx, intr.cy * sy, width, height, intr.distortion)


def pixel_to_ray(intr: Intrinsics, u: float, v: float) -> np.ndarray:
    """Ray (x, y, 1) in the optical frame through source pixel (u, v), undistorting when needed."""
    if intr.distorted:
        import cv2

        pts = np.array([[[u, v]]], dtype=np.float64)
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14)
        und = cv2.undistortPoints(pts, intr.matrix, np.array(intr.distortion), criteria=criteria)
        x, y = float(und[0, 0, 0]), float(und[0, 0, 1])
    else:
        x, y = (u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy
    return np.array([x, y, 1.0])


def ray_to_pixel(intr: Intrinsics, ray: Sequence[float]) -> tuple[float, float]:
    """Inverse of `pixel_to_ray`: project an optical-frame ray (z > 0) to a source pixel."""
    r = np.asarray(ray, dtype=np.float64)
    if r[2] <= 0:
        raise ValueError("ray points away from the image plane (z <= 0)")
    if intr.distorted:
        import cv2

        img, _ = cv2.projectPoints(
            r.reshape(1, 1, 3), np.zeros(3), np.zeros(3), intr.matrix, np.array(intr.distortion)
        )
        return float(img[0, 0, 0]), float(img[0, 0, 1])
    return intr.fx * r[0] / r[2] + intr.cx, intr.fy * r[1] / r[2] + intr.cy


def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) (radians): maps vectors of the rotated frame into the parent."""
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def rpy_from_rotation(r: np.ndarray) -> tuple[float, float, float]:
    """Inverse of `rotation_rpy` (pitch in [-pi/2, pi/2]); (roll, pitch, yaw) in radians."""
    pitch = math.asin(max(-1.0, min(1.0, -r[2, 0])))
    if abs(r[2, 0]) < 1.0 - 1e-12:
        roll = math.atan2(r[2, 1], r[2, 2])
        yaw = math.atan2(r[1, 0], r[0, 0])
    else:  # gimbal lock: roll and yaw share one axis; put it all in yaw
        roll = 0.0
        yaw = math.atan2(-r[0, 1], r[1, 1])
    return roll, pitch, yaw


def quaternion_to_rotation(q: Sequence[float]) -> np.ndarray:
    """Rotation matrix of a MAVLink quaternion (w, x, y, z); normalised first."""
    w, x, y, z = (float(c) for c in q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not n > 0 or not math.isfinite(n):
        raise ValueError(f"quaternion {tuple(q)} is not a rotation")
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def rotation_to_quaternion(r: np.ndarray) -> tuple[float, float, float, float]:
    """(w, x, y, z) with w >= 0 of a rotation matrix (Shepperd's method)."""
    t = r[0, 0] + r[1, 1] + r[2, 2]
    if t > 0:
        s = math.sqrt(t + 1.0) * 2
        q = (0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s)
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2]) * 2
        q = ((r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s)
    elif r[1, 1] > r[2, 2]:
        s = math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2]) * 2
        q = ((r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s)
    else:
        s = math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1]) * 2
        q = ((r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s)
    if q[0] < 0:
        q = tuple(-c for c in q)
    return q  # type: ignore[return-value]


def optical_to_mount(r_c: Sequence[float]) -> np.ndarray:
    return P_MOUNT_FROM_OPTICAL @ np.asarray(r_c, dtype=np.float64)


def mount_to_optical(r_m: Sequence[float]) -> np.ndarray:
    return P_MOUNT_FROM_OPTICAL.T @ np.asarray(r_m, dtype=np.float64)


def body_from_mount_fixed(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R_BM of a body-fixed camera mount (radians, relative to the body)."""
    return rotation_rpy(roll, pitch, yaw)


def body_from_mount_gimbal(
    gimbal_roll: float,
    gimbal_pitch: float,
    gimbal_yaw_rel: float,
    vehicle_roll: float,
    vehicle_pitch: float,
    vehicle_yaw: float,
) -> np.ndarray:
    """R_BM of a stabilised gimbal whose roll/pitch are horizon-referenced and whose yaw is body-relative.

    R_BM = R_BN . R_NM with R_NM = Rz(yaw_vehicle + yaw_gimbal_rel) Ry(pitch_g) Rx(roll_g); needs the vehicle
    attitude at the exposure time.
    """
    r_nb = rotation_rpy(vehicle_roll, vehicle_pitch, vehicle_yaw)
    r_nm = rotation_rpy(gimbal_roll, gimbal_pitch, vehicle_yaw + gimbal_yaw_rel)
    return r_nb.T @ r_nm


def local_frd_from_gimbal(gimbal_roll: float, gimbal_pitch: float, gimbal_yaw_rel: float) -> np.ndarray:
    """R_LM for LOCAL_FRD (yaw-aligned, levelled): Rz(yaw_rel) Ry(pitch) Rx(roll); no vehicle attitude."""
    return rotation_rpy(gimbal_roll, gimbal_pitch, gimbal_yaw_rel)


def body_to_local_frd(r_b: Sequence[float], vehicle_roll: float, vehicle_pitch: float) -> np.ndarray:
    """Body FRD -> LOCAL_FRD (the vehicle's yaw kept, roll and pitch removed)."""
    return rot_y(vehicle_pitch) @ rot_x(vehicle_roll) @ np.asarray(r_b, dtype=np.float64)


def local_frd_to_body(r_l: Sequence[float], vehicle_roll: float, vehicle_pitch: float) -> np.ndarray:
    return (rot_y(vehicle_pitch) @ rot_x(vehicle_roll)).T @ np.asarray(r_l, dtype=np.float64)


def body_to_ned(r_b: Sequence[float], roll: float, pitch: float, yaw: float) -> np.ndarray:
    return rotation_rpy(roll, pitch, yaw) @ np.asarray(r_b, dtype=np.float64)


def ned_to_body(r_n: Sequence[float], roll: float, pitch: float, yaw: float) -> np.ndarray:
    return rotation_rpy(roll, pitch, yaw).T @ np.asarray(r_n, dtype=np.float64)


def angles_from_ray(r: Sequence[float]) -> tuple[float, float]:
    """ArduPilot LANDING_TARGET angles of a ray in BODY_FRD / LOCAL_FRD: (atan2(y, z), atan2(-x, z)).

    Only rays below the frame's xy-plane (z > 0) can be a landing target.
    """
    x, y, z = (float(c) for c in r)
    if not z > 0:
        raise ValueError("ray does not point below the vehicle (z <= 0)")
    return math.atan2(y, z), math.atan2(-x, z)


def ray_from_angles(angle_x: float, angle_y: float) -> np.ndarray:
    """The LOS ArduPilot reconstructs: (-tan(angle_y), tan(angle_x), 1)."""
    return np.array([-math.tan(angle_y), math.tan(angle_x), 1.0])


def tangents_from_ray(r: Sequence[float]) -> tuple[float, float]:
    """PX4 irlock-style tangents (y/z, -x/z) of a body ray (landing_target_estimator, LTEST_SENS_ROT=2)."""
    x, y, z = (float(c) for c in r)
    if not z > 0:
        raise ValueError("ray does not point below the vehicle (z <= 0)")
    return y / z, -x / z


def ray_from_tangents(tx: float, ty: float) -> np.ndarray:
    return np.array([-ty, tx, 1.0])


def unit(v: Sequence[float]) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64)
    n = float(np.linalg.norm(a))
    if not n > 0:
        raise ValueError("zero vector has no direction")
    return a / n


def slant_distance(r_ned: Sequence[float], height_m: float) -> float:
    """Range along a ray to flat ground `height_m` below: h / unit(r).z (z down); inf when not below."""
    u = unit(r_ned)
    if not u[2] > 0:
        return math.inf
    return height_m / float(u[2])


def mount_ray_for_pixel(intr: Intrinsics, u: float, v: float) -> np.ndarray:
    """Pixel -> ray in the mount FRD frame."""
    return optical_to_mount(pixel_to_ray(intr, u, v))


def pixel_for_mount_ray(intr: Intrinsics, r_m: Sequence[float]) -> tuple[float, float]:
    return ray_to_pixel(intr, mount_to_optical(r_m))
