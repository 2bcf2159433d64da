"""The harness's own MAVLink link to the autopilot (pymavlink, as a GCS): telemetry for the camera
simulator and the track, STATUSTEXTs, and the mission commands (mode, arm, take off, go to, land,
point the gimbal).

ArduPilot and PX4 differ only in mode numbers and how a position is commanded; both are here.
"""

from __future__ import annotations

import bisect
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from payload.mavlink.link import mavutil_v2

from .camera import Pose, rotation_from_quaternion

log = logging.getLogger(__name__)

CAMERA_MIN_HEIGHT_M = 0.1  # the lens above the ground when the vehicle stands on it
ARDU_MODES = {"GUIDED": 4, "LOITER": 5, "LAND": 9}
PX4_MAIN_AUTO = 4
PX4_SUB = {"TAKEOFF": 2, "LOITER": 3, "LAND": 6, "PRECLAND": 9}
GIMBAL_COMPONENTS = (1, 154)  # the autopilot's mount driver, or a MAVLink gimbal (MAV_COMP_ID_GIMBAL)


EARTH_RADIUS_M = 6378137.0  # WGS-84 equatorial radius: local offsets of tens of metres, flat earth
HOME_SETTLE_TOL_M = 0.2  # PX4's home altitude counts as settled within this


def offset_latlon(lat: float, lon: float, north_m: float, east_m: float) -> tuple[float, float]:
    """(lat, lon) degrees `north_m`, `east_m` from (lat, lon): flat earth (offsets of tens of metres)."""
    return (
        lat + math.degrees(north_m / EARTH_RADIUS_M),
        lon + math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(lat)))),
    )


def wait_until(what: str, cond: Callable[[], bool], timeout_s: float, poll_s: float = 0.05) -> None:
    """Poll `cond` every `poll_s` until it holds; FlightError naming `what` after `timeout_s`."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return
        time.sleep(poll_s)
    raise FlightError(f"timed out after {timeout_s:.0f} s waiting for {what}")


def settled(samples: list[tuple[float, float]], now: float, window_s: float, tol: float) -> bool:
    """Whether a value sampled as (time, value) has stayed within `tol` of its newest sample for the
    last `window_s` before `now`: the samples of the window and the one in force at its start (a value
    that is re-sent only when it changes counts as held). PX4's home altitude moves while its
    estimator converges; the take-off altitude is taken from it."""
    start = now - window_s
    before = [v for t, v in samples if t <= start]
    if not before:
        return False
    held = [before[-1]] + [v for t, v in samples if t > start]
    return all(abs(v - held[-1]) <= tol for v in held)


def same_param(got: float, wanted: float) -> bool:
    """A parameter read back (float32 on the wire) equals the value that was set."""
    return abs(got - wanted) <= 1e-4 * max(1.0, abs(wanted))


@dataclass(frozen=True)
class GimbalSample:
    """One GIMBAL_DEVICE_ATTITUDE_STATUS as received: monotonic s, quaternion (w, x, y, z), and its
    frame by the flags ("horizon": yaw relative to the heading, or "earth")."""

    t: float
    q: tuple[float, float, float, float]
    frame: str


def gimbal_yaw_is_earth(flags: int) -> bool:
    """GIMBAL_DEVICE_FLAGS (MAVLink common): the yaw frame flags, else (older gimbals) YAW_LOCK."""
    mav = mavutil_v2().mavlink
    if flags & mav.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME:
        return True
    if flags & mav.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME:
        return False
    return bool(flags & mav.GIMBAL_DEVICE_FLAGS_YAW_LOCK)


def gimbal_pitch_deg(q: tuple[float, float, float, float]) -> float:
    """The pitch of a gimbal quaternion (ZYX, in [-90, 90]), degrees: -90 is straight down."""
    return math.degrees(math.asin(max(-1.0, min(1.0, -float(rotation_from_quaternion(q)[2, 0])))))


class FlightError(RuntimeError):
    """The scenario cannot go on (a timeout or a refusal), with what was waited for."""


@dataclass
class StatusText:
    t: float  # monotonic s
    severity: int
    text: str


@dataclass
class Telemetry:
    """Newest samples (with monotonic arrival times) and the records kept for the report."""

    pose: Pose | None = None
    local: tuple[float, float, float, float] | None = None  # t, n, e, d
    attitude: tuple[float, float, float, float] | None = None  # t, roll, pitch, yaw
    global_pos: Any = None
    heartbeat: Any = None
    armed: bool = False
    home: tuple[float, float, float] | None = None  # lat, lon (deg), alt (m, AMSL)
    texts: list[StatusText] = field(default_factory=list)
    track: list[tuple[float, float, float, float]] = field(default_factory=list)
    poses: list[Pose] = field(default_factory=list)  # every pose, for looking up a frame's attitude
    acks: dict[int, int] = field(default_factory=dict)
    gimbal: GimbalSample | None = None
    gimbal_samples: list[GimbalSample] = field(default_factory=list)
    params: dict[str, float] = field(default_factory=dict)  # PARAM_VALUE replies, by name


class VehicleLink:
    """A reader thread over one pymavlink connection; every wait is bounded."""

    def __init__(
        self, connection: str, autopilot: str, *, on_text: Callable[[StatusText], None] | None = None
    ):
        mavutil = mavutil_v2()
        self.autopilot = autopilot
        self.mav = mavutil.mavlink_connection(
            connection, source_system=255, source_component=190, autoreconnect=True
        )
        self.tm = Telemetry()
        self.on_text = on_text
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="gcs-rx", daemon=True)
        self._thread.start()
        self._last_hb_sent = 0.0
        self.sysid = 1  # latched from the autopilot's heartbeat (PX4 SITL instance N is system N + 1)
        self.ground_down = 0.0  # local z of the ground (set on the ground before take-off)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.mav.close()

    def _gcs_heartbeat(self) -> None:
        now = time.monotonic()
        if now - self._last_hb_sent >= 1.0:
            self._last_hb_sent = now
            m = self.mav.mav
            self.mav.mav.heartbeat_send(m.MAV_TYPE_GCS if hasattr(m, "MAV_TYPE_GCS") else 6, 8, 0, 0, 0)

    def _run(self) -> None:
        track_t = 0.0
        while not self._stop.is_set():
            try:
                self._gcs_heartbeat()
                msg = self.mav.recv_match(blocking=True, timeout=0.2)
            except Exception as exc:  # a socket closing under us at the end
                if self._stop.is_set():
                    return
                log.debug("gcs link: %s", exc)
                time.sleep(0.1)
                continue
            if msg is None:
                continue
            kind = msg.get_type()
            if kind == "GIMBAL_DEVICE_ATTITUDE_STATUS":
                if msg.get_srcComponent() in GIMBAL_COMPONENTS and all(math.isfinite(c) for c in msg.q):
                    frame = "earth" if gimbal_yaw_is_earth(int(msg.flags)) else "horizon"
                    g = GimbalSample(time.monotonic(), tuple(msg.q), frame)
                    with self._lock:
                        self.tm.gimbal = g
                        self.tm.gimbal_samples.append(g)
                continue
            if msg.get_srcComponent() != 1 and kind not in ("STATUSTEXT",):
                continue
            now = time.monotonic()
            with self._lock:
                tm = self.tm
                if kind == "HEARTBEAT" and msg.get_srcComponent() == 1 and msg.type not in (6, 18):
                    tm.heartbeat = msg
                    self.sysid = msg.get_srcSystem()
                    tm.armed = bool(msg.base_mode & 128)
                elif kind == "LOCAL_POSITION_NED":
                    tm.local = (now, msg.x, msg.y, msg.z)
                    if now - track_t >= 0.2:
                        tm.track.append(tm.local)
                        track_t = now
                elif kind == "ATTITUDE":
                    tm.attitude = (now, msg.roll, msg.pitch, msg.yaw)
                elif kind == "GLOBAL_POSITION_INT":
                    tm.global_pos = msg
                elif kind == "HOME_POSITION":
                    tm.home = (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
                elif kind == "COMMAND_ACK":
                    tm.acks[msg.command] = msg.result
                elif kind == "PARAM_VALUE":
                    name = msg.param_id.decode() if isinstance(msg.param_id, bytes) else msg.param_id
                    tm.params[name.rstrip("\x00")] = float(msg.param_value)
                elif kind == "STATUSTEXT":
                    st = StatusText(now, msg.severity, msg.text)
                    tm.texts.append(st)
                    if self.on_text:
                        self.on_text(st)
                if tm.attitude and kind in ("LOCAL_POSITION_NED", "ATTITUDE"):
                    # before the EKF has a local position the vehicle stands at home: the camera still
                    # sees the ground (as a real one would); it is never below CAMERA_MIN_HEIGHT_M
                    tl, n, e, d = tm.local or (0.0, 0.0, 0.0, self.ground_down)
                    ta, r, p, y = tm.attitude
                    down = min(d - self.ground_down, -CAMERA_MIN_HEIGHT_M)
                    g = tm.gimbal
                    tm.pose = Pose(
                        n,
                        e,
                        down,
                        r,
                        p,
                        y,
                        int(max(ta, tl) * 1e9),
                        None if g is None else g.q,
                        "horizon" if g is None else g.frame,
                    )
                    tm.poses.append(tm.pose)

    # --- queries -------------------------------------------------------------------------------
    def pose_at(self, t_ns: int) -> Pose | None:
        """The pose nearest in time to `t_ns` (monotonic ns)."""
        with self._lock:
            poses = self.tm.poses
            i = bisect.bisect_left(poses, t_ns, key=lambda p: p.t_ns)
            cands = poses[max(0, i - 1) : i + 1]
        return min(cands, key=lambda p: abs(p.t_ns - t_ns)) if cands else None

    def pose(self) -> Pose | None:
        """Newest pose; its t_ns is on time.monotonic_ns()'s clock (arrival of the newer sample)."""
        with self._lock:
            return self.tm.pose

    def wait(self, what: str, cond: Callable[[], bool], timeout_s: float) -> None:
        wait_until(what, cond, timeout_s)

    def text_seen(self, needle: str, since: float = 0.0) -> bool:
        with self._lock:
            return any(needle in t.text and t.t >= since for t in self.tm.texts)

    def set_ground_here(self) -> None:
        """Take the current local z as the ground (PX4's EKF origin can sit a few dm off it)."""
        with self._lock:
            if self.tm.local is not None:
                self.ground_down = self.tm.local[3]

    def height(self) -> float | None:
        p = self.pose()
        return None if p is None else -p.down

    # --- commands --------------------------------------------------------------------------------
    def command(self, cmd: int, *params: float, wait_s: float = 3.0, tries: int = 3) -> int | None:
        """COMMAND_LONG to the autopilot; the ACK result (None if none came)."""
        p = list(params) + [0.0] * (7 - len(params))
        for _ in range(tries):
            with self._lock:
                self.tm.acks.pop(cmd, None)
            self.mav.mav.command_long_send(self.sysid, 1, cmd, 0, *p)
            end = time.monotonic() + wait_s
            while time.monotonic() < end:
                with self._lock:
                    if cmd in self.tm.acks:
                        return self.tm.acks[cmd]
                time.sleep(0.05)
        return None

    def request_streams(self, hz: float = 25.0, *, gimbal: bool = False) -> None:
        """Message intervals for what the camera simulator and the report need (with `gimbal`, its
        GIMBAL_DEVICE_ATTITUDE_STATUS too)."""
        # LOCAL_POSITION_NED, ATTITUDE, GLOBAL_POSITION_INT, HOME_POSITION (, GIMBAL_DEVICE_ATTITUDE_STATUS)
        for msg_id in (32, 30, 33, 242, *((285,) if gimbal else ())):
            rate = 1.0 if msg_id == 242 else hz
            self.command(511, msg_id, 1e6 / rate, wait_s=1.0, tries=2)

    def point_gimbal(self, pitch_deg: float, timeout_s: float = 30.0) -> None:
        """MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW: pitch `pitch_deg` (horizon-referenced), yaw 0 relative
        to the vehicle (yaw follow); re-sent until the gimbal reports that pitch within 1 degree."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self.command(1000, pitch_deg, 0.0, math.nan, math.nan, 0, 0, 0, wait_s=1.0, tries=1)
            time.sleep(1.0)
            with self._lock:
                g = self.tm.gimbal
            if (
                g is not None
                and time.monotonic() - g.t < 1.0
                and abs(gimbal_pitch_deg(g.q) - pitch_deg) < 1.0
            ):
                return
        raise FlightError(
            f"timed out after {timeout_s:.0f} s waiting for the gimbal to pitch {pitch_deg:g} deg"
        )

    def read_params(self, names: list[str], timeout_s: float = 10.0) -> dict[str, float]:
        """The autopilot's values of `names` (PARAM_REQUEST_READ, re-asked each second until all
        replied: UDP can lose one); FlightError naming the missing ones after `timeout_s`."""
        deadline = time.monotonic() + timeout_s
        while True:
            with self._lock:
                got = {n: self.tm.params[n] for n in names if n in self.tm.params}
            missing = [n for n in names if n not in got]
            if not missing:
                return got
            if time.monotonic() > deadline:
                raise FlightError(f"the autopilot did not report parameter(s) {', '.join(missing)}")
            for name in missing:
                self.mav.mav.param_request_read_send(self.sysid, 1, name.encode(), -1)
            ask_again = time.monotonic() + 1.0
            while time.monotonic() < ask_again and not all(n in self.tm.params for n in names):
                time.sleep(0.05)

    def param_set(self, name: str, value: float, param_type: int = 9) -> None:
        self.mav.mav.param_set_send(self.sysid, 1, name.encode(), value, param_type)

    def set_params(self, values: dict[str, float], timeout_s: float = 10.0) -> dict[str, float]:
        """Set float parameters (PARAM_SET, REAL32) and read each back: the set is re-sent each second
        until the autopilot's PARAM_VALUE carries the value (UDP can lose either); FlightError naming
        the ones it did not take after `timeout_s`. Returns the values read back."""
        with self._lock:
            for name in values:
                self.tm.params.pop(name, None)
        deadline = time.monotonic() + timeout_s
        while True:
            with self._lock:
                got = {n: self.tm.params[n] for n in values if n in self.tm.params}
            wrong = [n for n, v in values.items() if n not in got or not same_param(got[n], v)]
            if not wrong:
                return got
            if time.monotonic() > deadline:
                raise FlightError(
                    "the autopilot did not take parameter(s) "
                    + ", ".join(f"{n}={values[n]:g} (read back {got.get(n)})" for n in wrong)
                )
            for name in wrong:
                self.param_set(name, values[name])
            time.sleep(1.0)

    def set_mode(self, name: str) -> None:
        if self.autopilot == "ardupilot":
            res = self.command(176, 1, ARDU_MODES[name])
        else:
            res = self.command(176, 1, PX4_MAIN_AUTO, PX4_SUB[name])
        if res != 0:
            raise FlightError(f"mode {name} refused (ack {res})")

    def arm(self) -> None:
        res = self.command(400, 1)
        if res != 0:
            raise FlightError(f"arming refused (ack {res})")

    def takeoff(self, alt_m: float) -> None:
        if self.autopilot == "ardupilot":
            res = self.command(22, 0, 0, 0, 0, 0, 0, alt_m)
        else:
            with self._lock:
                home = self.tm.home
            # PX4 takes param 7 as AMSL; NaN would mean MIS_TAKEOFF_ALT (a PARAM_SET over UDP can be lost)
            alt = home[2] + alt_m if home is not None else math.nan
            res = self.command(22, -1, 0, 0, math.nan, math.nan, math.nan, alt)
        if res != 0:
            raise FlightError(f"takeoff refused (ack {res})")

    def goto_local(self, north: float, east: float, alt_m: float) -> None:
        """Fly to a local NED point at `alt_m` above home (GUIDED / PX4 reposition)."""
        if self.autopilot == "ardupilot":
            self.mav.mav.set_position_target_local_ned_send(
                0, self.sysid, 1, 1, 0b0000111111111000, north, east, -alt_m, 0, 0, 0, 0, 0, 0, 0, 0
            )
            return
        with self._lock:
            home = self.tm.home
        if home is None:
            raise FlightError("no HOME_POSITION from PX4")
        lat, lon = offset_latlon(home[0], home[1], north, east)
        # MAV_CMD_DO_REPOSITION as COMMAND_INT (lat/lon as degE7)
        self.mav.mav.command_int_send(
            self.sysid, 1, 0, 192, 0, 0, -1, 1, 0, math.nan, int(lat * 1e7), int(lon * 1e7), home[2] + alt_m
        )
