"""Pinhole cameras (OpenCV convention: x right, y down, z forward; pixel (u, v) integer-centred) and
the random placement the paper describes: a height above the aimed-at terrain point, a deflection
from nadir, and a random roll (yaw of the image)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Camera:
    """Intrinsics plus pose; `rotation` maps camera axes to world (columns: right, down, forward)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    position: np.ndarray
    rotation: np.ndarray

    def pixel_rays(self) -> np.ndarray:
        """Unit world directions through every pixel centre, row-major (H*W, 3)."""
        u = ((np.arange(self.width, dtype=np.float32) - self.cx) / self.fx).astype(np.float32)
        v = ((np.arange(self.height, dtype=np.float32) - self.cy) / self.fy).astype(np.float32)
        d = np.empty((self.height, self.width, 3), dtype=np.float32)
        d[..., 0] = u[None, :]
        d[..., 1] = v[:, None]
        d[..., 2] = 1.0
        d /= np.sqrt((d * d).sum(axis=-1, keepdims=True))
        return d.reshape(-1, 3) @ self.rotation.T.astype(np.float32)

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates (N, 2) and depth along the optical axis (N,) of world points."""
        cam = (np.asarray(points, dtype=float) - self.position) @ self.rotation
        z = cam[:, 2]
        uv = np.stack([self.fx * cam[:, 0] / z + self.cx, self.fy * cam[:, 1] / z + self.cy], axis=1)
        return uv, z

    def as_record(self) -> dict[str, float]:
        """Flat fields for the data-set index: intrinsics, position and rotation (row-major)."""
        rec: dict[str, float] = {
            "width": self.width,
            "height": self.height,
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "cam_x": float(self.position[0]),
            "cam_y": float(self.position[1]),
            "cam_z": float(self.position[2]),
        }
        for i in range(3):
            for j in range(3):
                rec[f"r{i}{j}"] = float(self.rotation[i, j])
        return rec


def intrinsics(width: int, height: int, hfov_deg: float) -> tuple[float, float, float, float]:
    """(fx, fy, cx, cy) for square pixels and a horizontal field of view."""
    fx = (width / 2.0) / np.tan(np.radians(hfov_deg) / 2.0)
    return fx, fx, (width - 1) / 2.0, (height - 1) / 2.0


def look_at(position: np.ndarray, target: np.ndarray, roll: float = 0.0) -> np.ndarray:
    """World-from-camera rotation looking from `position` at `target`, rotated by `roll` about the axis.

    Roll 0 keeps world up at the image top (or, looking straight down, world +y).
    """
    f = np.asarray(target, dtype=float) - np.asarray(position, dtype=float)
    f /= np.linalg.norm(f)
    up = np.array([0.0, 0.0, 1.0]) if abs(f[2]) < 0.999 else np.array([0.0, 1.0, 0.0])
    right = np.cross(f, up)
    right /= np.linalg.norm(right)
    down = np.cross(f, right)
    c, s = np.cos(roll), np.sin(roll)
    return np.stack([c * right + s * down, -s * right + c * down, f], axis=1)


@dataclass(frozen=True)
class CameraOptions:
    """Random camera placement (defaults from the issue: the paper says 5-20 m, its code 15-45 m)."""

    width: int = 512  # image width in pixels
    height: int = 512  # image height in pixels
    hfov_deg: float = 65.0  # horizontal field of view
    min_height_m: float = 5.0  # camera height above the aimed-at terrain point
    max_height_m: float = 45.0
    max_deflection_deg: float = 45.0  # angle of the optical axis from straight down


def camera_from_target(
    target: np.ndarray, height: float, deflection: float, azimuth: float, roll: float, opts: CameraOptions
) -> Camera:
    """The camera `height` m above `target`, looking at it from `deflection` rad off nadir."""
    offset = height * np.tan(deflection)
    position = np.asarray(target, dtype=float) + np.array(
        [offset * np.cos(azimuth), offset * np.sin(azimuth), height]
    )
    fx, fy, cx, cy = intrinsics(opts.width, opts.height, opts.hfov_deg)
    return Camera(opts.width, opts.height, fx, fy, cx, cy, position, look_at(position, target, roll))
