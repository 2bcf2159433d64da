"""Latest autopilot telemetry with the local monotonic time it arrived, and autopilot-reboot detection."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from payload import geometry

# GIMBAL_DEVICE_FLAGS (MAVLink common.xml; tests check them against pymavlink's enum)
GIMBAL_FLAGS_YAW_LOCK = 16
GIMBAL_FLAGS_YAW_IN_VEHICLE_FRAME = 32
GIMBAL_FLAGS_YAW_IN_EARTH_FRAME = 64
MAX_RATE_ABS = 2 * math.pi  # |angle| of any attitude field beyond this is not an attitude
ROTATION_PITCH_270 = 25  # MAV_SENSOR_ROTATION_PITCH_270: facing down
SIGNAL_QUALITY_INVALID = 1  # DISTANCE_SENSOR.signal_quality: 0 unknown, 1 invalid, 100 perfect
# Landing modes in HEARTBEAT.custom_mode (tests check them against pymavlink's mode tables)
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
COPTER_TYPES = frozenset({2, 3, 4, 13, 14, 15, 29})  # MAV_TYPE quad, coaxial, heli, hexa, octo, tri, dodeca
ARDUCOPTER_LAND = 9  # ArduCopter's LAND mode number
PX4_MAIN_AUTO = 4  # px4_custom_mode.h: main mode AUTO in bits 16-23
PX4_SUB_LANDING = frozenset({6, 9})  # sub modes AUTO_LAND and AUTO_PRECLAND in bits 24-31


@dataclass(frozen=True)
class Attitude:
    roll: float
    pitch: float
    yaw: float
    rx_ns: int


@dataclass(frozen=True)
class Gimbal:
    """Gimbal roll/pitch (horizon-referenced) and yaw, relative to the body unless `yaw_earth`."""

    roll: float
    pitch: float
    yaw: float
    yaw_earth: bool
    rx_ns: int


@dataclass(frozen=True)
class Scalar:
    value: float
    rx_ns: int


@dataclass(frozen=True)
class Flag:
    value: bool
    rx_ns: int


def is_landing_mode(autopilot: int, mav_type: int, base_mode: int, custom_mode: int) -> bool:
    """True when a HEARTBEAT says the vehicle is in a mode that lands it where a target says: ArduCopter
    LAND, PX4 AUTO.LAND or AUTO.PRECLAND. Other autopilots and vehicle types: False (unknown)."""
    if not base_mode & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return False
    if autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
        return mav_type in COPTER_TYPES and custom_mode == ARDUCOPTER_LAND
    if autopilot == MAV_AUTOPILOT_PX4:
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        return main == PX4_MAIN_AUTO and sub in PX4_SUB_LANDING
    return False


@dataclass(frozen=True)
class Position:
    north: float
    east: float
    down: float
    rx_ns: int


@dataclass
class Telemetry:
    """What the rx task last heard; `attitude_at` picks the sample nearest an exposure time."""

    attitude: Attitude | None = None
    gimbal: Gimbal | None = None
    rangefinder: Scalar | None = None  # metres, downward sensor
    relative_alt: Scalar | None = None  # metres above home
    local_position: Position | None = None
    landing_mode: Flag | None = None  # the autopilot's last HEARTBEAT: in a landing mode or not
    gimbal_seen: bool = False  # a gimbal has reported since start (kept across `clear()`)
    rangefinder_seen: bool = False  # a valid downward rangefinder has reported (kept across `clear()`)
    height_range_m: tuple[float, float] = (0.3, 150.0)  # heights outside are not heights
    _attitudes: deque[Attitude] = field(default_factory=lambda: deque(maxlen=64))
    _gimbals: deque[Gimbal] = field(default_factory=lambda: deque(maxlen=64))
    _positions: deque[Position] = field(default_factory=lambda: deque(maxlen=64))

    def update(self, msg: Any, rx_ns: int) -> None:
        """Take one received MAVLink message (others, and non-finite or impossible values, are ignored)."""
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            modes = (int(msg.autopilot), int(msg.type), int(msg.base_mode), int(msg.custom_mode))
            self.landing_mode = Flag(is_landing_mode(*modes), rx_ns)
        elif kind == "ATTITUDE":
            rpy = (float(msg.roll), float(msg.pitch), float(msg.yaw))
            if not all(math.isfinite(a) and abs(a) <= MAX_RATE_ABS for a in rpy):
                return
            self.attitude = Attitude(*rpy, rx_ns)
            self._attitudes.append(self.attitude)
        elif kind == "GIMBAL_DEVICE_ATTITUDE_STATUS":
            try:
                r = geometry.quaternion_to_rotation(msg.q)
            except ValueError:
                return
            roll, pitch, yaw = geometry.rpy_from_rotation(r)
            flags = int(msg.flags)
            if flags & GIMBAL_FLAGS_YAW_IN_EARTH_FRAME:
                earth = True
            elif flags & GIMBAL_FLAGS_YAW_IN_VEHICLE_FRAME:
                earth = False
            else:  # older gimbals: yaw lock means earth-referenced yaw
                earth = bool(flags & GIMBAL_FLAGS_YAW_LOCK)
            self._gimbal(Gimbal(roll, pitch, yaw, earth, rx_ns))
        elif kind == "MOUNT_STATUS":
            cd = math.radians(0.01)
            rpy = (msg.pointing_b * cd, msg.pointing_a * cd, msg.pointing_c * cd)
            if all(abs(a) <= MAX_RATE_ABS for a in rpy):
                self._gimbal(Gimbal(*rpy, False, rx_ns))
        elif kind == "DISTANCE_SENSOR":
            invalid = getattr(msg, "signal_quality", 0) == SIGNAL_QUALITY_INVALID
            if (
                msg.orientation == ROTATION_PITCH_270
                and not invalid
                and msg.min_distance <= msg.current_distance <= msg.max_distance
                and msg.current_distance > 0
            ):
                h = msg.current_distance / 100.0
                if self._plausible_height(h):
                    self.rangefinder = Scalar(h, rx_ns)
                    self.rangefinder_seen = True
        elif kind == "GLOBAL_POSITION_INT":
            h = msg.relative_alt / 1000.0
            if self._plausible_height(h):
                self.relative_alt = Scalar(h, rx_ns)
        elif kind == "LOCAL_POSITION_NED":
            xyz = (float(msg.x), float(msg.y), float(msg.z))
            if not all(math.isfinite(c) and abs(c) < 1e6 for c in xyz):
                return
            self.local_position = Position(*xyz, rx_ns)
            self._positions.append(self.local_position)

    def _plausible_height(self, h: float) -> bool:
        lo, hi = self.height_range_m
        return math.isfinite(h) and lo <= h <= hi

    def _gimbal(self, g: Gimbal) -> None:
        if not all(math.isfinite(a) for a in (g.roll, g.pitch, g.yaw)):
            return
        self.gimbal = g
        self._gimbals.append(g)
        self.gimbal_seen = True

    def gimbal_at(self, t_ns: int, max_age_ns: int) -> Gimbal | None:
        """The gimbal sample received nearest to `t_ns` (the exposure), if one lies within `max_age_ns`."""
        samples = [*self._gimbals, *([self.gimbal] if self.gimbal else [])]
        best = min(samples, key=lambda g: abs(g.rx_ns - t_ns), default=None)
        if best is None or abs(best.rx_ns - t_ns) > max_age_ns:
            return None
        return best

    def attitude_at(self, t_ns: int, max_age_ns: int) -> Attitude | None:
        """The attitude sample received nearest to `t_ns`, if one lies within `max_age_ns` of it."""
        best = min(self._attitudes, key=lambda a: abs(a.rx_ns - t_ns), default=None)
        if best is None or abs(best.rx_ns - t_ns) > max_age_ns:
            return None
        return best

    def position_at(self, t_ns: int, max_age_ns: int) -> Position | None:
        """The local position received nearest to `t_ns` (the exposure), if one lies within `max_age_ns`."""
        samples = [*self._positions, *([self.local_position] if self.local_position else [])]
        best = min(samples, key=lambda p: abs(p.rx_ns - t_ns), default=None)
        if best is None or abs(best.rx_ns - t_ns) > max_age_ns:
            return None
        return best

    def height_m(self, now_ns: int, max_age_ns: int) -> float | None:
        """Height above ground: a fresh rangefinder; the relative altitude (a flat-ground guess) only
        where no rangefinder has ever reported: a valid rangefinder gone quiet is not replaced by a
        worse guess (over a roof or a slope the altitude above home is not the height)."""
        sources = (self.rangefinder,) if self.rangefinder_seen else (self.rangefinder, self.relative_alt)
        for s in sources:
            if s is not None and now_ns - s.rx_ns <= max_age_ns and s.value > 0:
                return s.value
        return None

    def fresh_gimbal(self, now_ns: int, max_age_ns: int) -> Gimbal | None:
        g = self.gimbal
        return g if g is not None and now_ns - g.rx_ns <= max_age_ns else None

    def fresh_position(self, now_ns: int, max_age_ns: int) -> Position | None:
        p = self.local_position
        return p if p is not None and now_ns - p.rx_ns <= max_age_ns else None

    def landing(self, now_ns: int, max_age_ns: int) -> bool:
        """The last HEARTBEAT, no older than `max_age_ns`, said the vehicle is in a landing mode."""
        f = self.landing_mode
        return f is not None and f.value and now_ns - f.rx_ns <= max_age_ns

    def clear(self) -> None:
        """Drop everything (after an autopilot reboot)."""
        self.attitude = self.gimbal = self.rangefinder = self.relative_alt = self.local_position = None
        self.landing_mode = None
        self._attitudes.clear()
        self._gimbals.clear()
        self._positions.clear()


@dataclass
class RebootDetector:
    """Autopilot reboot (or link return): a heartbeat gap, or time_boot_ms going backwards."""

    heartbeat_timeout_s: float = 3.0
    backwards_tolerance_ms: int = 500
    _last_hb: float | None = None
    _last_boot_ms: int | None = None

    def on_heartbeat(self, now_s: float) -> bool:
        """True when heartbeats return after a gap (the autopilot may have rebooted: re-request rates)."""
        gap = self._last_hb is not None and now_s - self._last_hb > self.heartbeat_timeout_s
        self._last_hb = now_s
        return gap

    def on_time_boot_ms(self, ms: int) -> bool:
        """True when the autopilot's boot clock jumps backwards."""
        back = self._last_boot_ms is not None and ms < self._last_boot_ms - self.backwards_tolerance_ms
        self._last_boot_ms = ms
        return back

    def heartbeat_age(self, now_s: float) -> float | None:
        return None if self._last_hb is None else now_s - self._last_hb
