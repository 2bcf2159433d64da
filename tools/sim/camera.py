"""Camera simulator: what the payload camera sees of a flat SimScene from a vehicle pose, and a
server that streams those frames to `payload run` (`camera.source = stream:127.0.0.1:PORT`).

Rendering is one homography per frame (cv2.warpPerspective of the top-down scene), so it keeps up in
real time beside SITL and the payload. Pinhole, centre W/2, H/2. Two mounts:
- fixed (default): optical x = body right, optical y = body rear, optical z = body down (payload's
  default mount, pitch -90: image up is the nose);
- gimbal: the pose carries the gimbal's attitude as the autopilot reports it (the quaternion of
  GIMBAL_DEVICE_ATTITUDE_STATUS, as MAVLink defines it: roll and pitch horizon-referenced, yaw
  relative to the vehicle's heading ("horizon") or, when flagged, to north ("earth")); the camera
  looks along the gimbal's x axis (optical x = gimbal right, optical y = gimbal down), so pitch -90
  is nadir with image up = the vehicle's heading, whatever the vehicle's roll and pitch.
"""

from __future__ import annotations

import contextlib
import logging
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from payload.service.stream import encode_frame

from .scene import SimScene

log = logging.getLogger(__name__)

# body axes of the optical axes (columns): x right -> body y, y down -> body -x, z forward -> body z
R_BODY_OPTICAL = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
# gimbal (mount FRD) axes of the optical axes: x right -> mount y, y down -> mount z, z forward -> mount x
R_MOUNT_OPTICAL = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


@dataclass(frozen=True)
class CameraModel:
    width: int = 640
    height: int = 480
    hfov_deg: float = 65.0
    noise_sigma: float = 2.0  # sensor noise in gray levels

    @property
    def k(self) -> np.ndarray:
        f = (self.width / 2.0) / np.tan(np.radians(self.hfov_deg) / 2.0)
        return np.array([[f, 0.0, self.width / 2.0], [0.0, f, self.height / 2.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class Pose:
    """Vehicle pose in local NED (m) and attitude (rad, MAVLink ZYX); t_ns its monotonic time.

    `gimbal_q` (w, x, y, z): the gimbal's attitude as reported (None: the fixed mount), in
    `gimbal_frame` ("horizon" or "earth", see the module docstring)."""

    north: float
    east: float
    down: float
    roll: float
    pitch: float
    yaw: float
    t_ns: int = 0
    gimbal_q: tuple[float, float, float, float] | None = None
    gimbal_frame: str = "horizon"


def rotation_ned_from_body(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll): body FRD vectors to NED."""
    cr, sr, cp, sp, cy, sy = (
        np.cos(roll),
        np.sin(roll),
        np.cos(pitch),
        np.sin(pitch),
        np.cos(yaw),
        np.sin(yaw),
    )
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return rz @ ry @ rx


def rotation_from_quaternion(q: tuple[float, float, float, float]) -> np.ndarray:
    """Rotation matrix of a (w, x, y, z) quaternion (normalised first): rotated-frame vectors to parent."""
    w, x, y, z = np.asarray(q, float) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def rotation_ned_from_optical(pose: Pose) -> np.ndarray:
    """Camera optical axes in NED: the body-fixed nadir mount, or the gimbal's reported attitude.

    A "horizon" quaternion is Rz(yaw_rel) Ry(pitch) Rx(roll) with horizon-referenced roll and pitch,
    so in NED it is Rz(vehicle yaw) times it; an "earth" one is in NED already. No Euler angles are
    taken out of it (pitch -90 is a gimbal lock for them)."""
    if pose.gimbal_q is None:
        return rotation_ned_from_body(pose.roll, pose.pitch, pose.yaw) @ R_BODY_OPTICAL
    if pose.gimbal_frame == "horizon":
        r_ned_frame = rotation_ned_from_body(0.0, 0.0, pose.yaw)
    elif pose.gimbal_frame == "earth":
        r_ned_frame = np.eye(3)
    else:
        raise ValueError(f"gimbal frame {pose.gimbal_frame!r}: expected horizon or earth")
    return r_ned_frame @ rotation_from_quaternion(pose.gimbal_q) @ R_MOUNT_OPTICAL


def homography(scene: SimScene, pose: Pose, cam: CameraModel) -> np.ndarray:
    """3x3 map from scene pixels (col, row, 1) to camera pixels for the ground plane down = 0."""
    res = scene.res_m
    s = np.array(
        [[0.0, -res, scene.north_max - 0.5 * res], [res, 0.0, scene.east_min + 0.5 * res], [0.0, 0.0, 1.0]]
    )
    m = np.array([[1.0, 0.0, -pose.north], [0.0, 1.0, -pose.east], [0.0, 0.0, -pose.down]])
    r_cn = rotation_ned_from_optical(pose).T
    return cam.k @ r_cn @ m @ s


def render(
    scene: SimScene, pose: Pose, cam: CameraModel, rng: np.random.Generator | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(BGR image, bool safe map) seen from `pose`; outside the scene the texture is mirrored (and unsafe)."""
    h = homography(scene, pose, cam)
    size = (cam.width, cam.height)
    img = cv2.warpPerspective(scene.image, h, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    safe = cv2.warpPerspective(
        scene.safe.astype(np.uint8),
        h,
        size,
        flags=cv2.INTER_NEAREST,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=0,
    )
    img = _with_fine_detail(img, scene, pose, cam, size)
    if rng is not None and cam.noise_sigma > 0:
        noise = np.empty(img.shape, np.int16)
        cv2.randn(noise, 0, cam.noise_sigma)
        img = cv2.add(img, noise, dtype=cv2.CV_8U)
    return img, safe > 0


DETAIL_CELL_M = 0.002  # a ground-anchored detail tile (2 mm cells, repeating every 0.5 m) for close views
DETAIL_AMPLITUDE = 0.25  # relative brightness modulation


def _detail_tile(n: int = 256) -> np.ndarray:
    """A fixed seamless-enough gray tile in [1 - A, 1 + A] (multi-scale noise, wrapped)."""
    rng = np.random.default_rng(12345)
    tile = np.zeros((n, n), np.float32)
    for cells, amp in ((8, 0.5), (32, 0.3), (128, 0.2)):
        knots = rng.standard_normal((cells, cells)).astype(np.float32)
        tile += (
            amp
            * cv2.resize(np.tile(knots, (3, 3)), (3 * n, 3 * n), interpolation=cv2.INTER_CUBIC)[
                n : 2 * n, n : 2 * n
            ]
        )
    tile /= max(1e-6, float(np.abs(tile).max()))
    return 1.0 + DETAIL_AMPLITUDE * tile


_TILE: list[np.ndarray] = []


def _with_fine_detail(img: np.ndarray, scene: SimScene, pose: Pose, cam: CameraModel, size) -> np.ndarray:
    """Modulate the view with a ground-anchored fine texture where the scene's own cells are coarser
    than the camera's pixels (close to the ground the top-down image alone is upsampled blur, which
    the frame gate rightly rejects; real ground has detail at every scale). Cheap: one more warp."""
    gsd = -pose.down * 2.0 * np.tan(np.radians(cam.hfov_deg) / 2.0) / cam.width  # metres per pixel, nadir
    if gsd >= scene.res_m:
        return img
    if not _TILE:
        _TILE.append(_detail_tile())
    tile = _TILE[0]
    fine = SimScene(
        "detail",
        np.zeros((1, 1, 3), np.uint8),
        np.zeros((1, 1), bool),
        DETAIL_CELL_M,
        north_max=0.0,
        east_min=0.0,
    )
    fine.safe = np.zeros(tile.shape, bool)  # only its geometry is used
    h = homography(fine, pose, cam)
    mod = cv2.warpPerspective(tile, h, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    weight = float(np.clip((scene.res_m - gsd) / scene.res_m, 0.0, 1.0))  # fade in as pixels get finer
    mod = 1.0 + weight * (mod - 1.0)
    return np.clip(img.astype(np.float32) * mod[..., None], 0, 255).astype(np.uint8)


def ground_point(pose: Pose, cam: CameraModel, u: float, v: float) -> tuple[float, float] | None:
    """(north, east) where pixel (u, v) meets the ground; None if it looks above the horizon."""
    ray_c = np.linalg.solve(cam.k, np.array([u, v, 1.0]))
    ray_n = rotation_ned_from_optical(pose) @ ray_c
    if ray_n[2] <= 1e-9:
        return None
    t = -pose.down / ray_n[2]
    return pose.north + t * ray_n[0], pose.east + t * ray_n[1]


class FrameServer:
    """Streams rendered frames to one client at a time on 127.0.0.1 at `fps` (bounded by `stop()`).

    `pose_fn()` returns the newest Pose (or None: nothing is sent until a pose is known). The frame's
    exposure time is the pose's own time, so the payload looks up the attitude the image was made with.
    """

    def __init__(
        self,
        scene: SimScene,
        pose_fn: Callable[[], Pose | None],
        cam: CameraModel,
        *,
        fps: float = 10.0,
        seed: int = 0,
    ) -> None:
        self.scene, self.pose_fn, self.cam, self.fps = scene, pose_fn, cam, fps
        self._rng = np.random.default_rng(seed)
        self._srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._srv.bind(("127.0.0.1", 0))
        self._srv.listen(1)
        self._srv.settimeout(0.2)
        self.port = int(self._srv.getsockname()[1])
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="camera-sim", daemon=True)
        self.sent = 0
        self.render_ms: list[float] = []
        self.send_times: list[float] = []

    @property
    def source(self) -> str:
        return f"stream:127.0.0.1:{self.port}"

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(3.0)
        self._srv.close()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._srv.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            with contextlib.closing(conn):
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                self._serve(conn)

    def _serve(self, conn: socket.socket) -> None:
        period = 1.0 / self.fps
        nxt = time.monotonic()
        while not self._stop.is_set():
            delay = nxt - time.monotonic()
            if delay > 0:
                self._stop.wait(delay)
            nxt = max(nxt + period, time.monotonic() - period)
            pose = self.pose_fn()
            if pose is None:
                continue
            t0 = time.perf_counter()
            img, _ = render(self.scene, pose, self.cam, self._rng)
            self.render_ms.append((time.perf_counter() - t0) * 1e3)
            try:
                conn.sendall(encode_frame(img, pose.t_ns or time.monotonic_ns(), self.sent))
            except OSError:
                return
            self.sent += 1
            self.send_times.append(time.monotonic())
