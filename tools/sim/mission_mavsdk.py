"""The mission flown through MAVSDK (`--mission mavsdk`): an independent second MAVLink implementation
beside the harness's own pymavlink link, which keeps the pose, the records and touchdown detection.

MAVSDK (the `mavsdk` package, 4.x: ctypes around an in-process libcmavsdk) connects as a second GCS
(system 245, component 190; the harness's link is 255): on ArduPilot to SERIAL2 (TCP 5763+10N), on
PX4 to the onboard payload link (UDP 14280+N, its own link: PX4 answers the last sender on each).
The steps: wait until the autopilot is ready (its own STATUSTEXT / home), arm, take off to `alt_m`,
fly to the start point (Action.goto_location, relative to the vehicle's own global and local fix),
then land: ArduPilot Action.land() (LAND; precision landing with PLND_ENABLED=1), PX4
Action.land() (AUTO.LAND) or AUTO.PRECLAND through MavlinkDirect (DO_SET_MODE 1, 4, 9: no Action).
Every wait is bounded and raises FlightError with what it waited for.
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from .vehicle import HOME_SETTLE_TOL_M, FlightError, offset_latlon, settled, wait_until

log = logging.getLogger(__name__)

MAV_CMD_DO_SET_MODE = 176
PX4_PRECLAND = (1.0, 4.0, 9.0)  # base mode custom, main mode AUTO, sub mode PRECLAND


def connection_url(autopilot: str, instance: int) -> str:
    """Where MAVSDK connects for SITL instance `instance` (a link of its own, beside the harness's)."""
    if autopilot == "ardupilot":
        return f"tcpout://127.0.0.1:{5763 + 10 * instance}"  # SERIAL2
    return f"udpout://127.0.0.1:{14280 + instance}"  # PX4's onboard payload link


def global_target(
    here_global: tuple[float, float, float],
    here_local: tuple[float, float, float],
    want_local: tuple[float, float, float],
) -> tuple[float, float, float]:
    """(lat deg, lon deg, AMSL m) of the local point `want_local` (north, east, height), from where the
    vehicle is now in both frames: the offset is applied to the vehicle's own fix, so a home or EKF
    origin that sits off the local frame's origin (PX4's home altitude moves while it converges)
    does not shift the target. Flat earth: the offsets are tens of metres."""
    lat, lon, amsl = here_global
    dn, de, dh = (w - h for w, h in zip(want_local, here_local, strict=True))
    return (*offset_latlon(lat, lon, dn, de), amsl + dh)


def set_mode_command(target_system: int, params: tuple[float, ...]) -> dict:
    """COMMAND_LONG fields (MavlinkDirect JSON) of MAV_CMD_DO_SET_MODE with `params`."""
    p = list(params) + [0.0] * (7 - len(params))
    fields = {"target_system": target_system, "target_component": 1, "command": MAV_CMD_DO_SET_MODE}
    fields["confirmation"] = 0
    fields.update({f"param{i + 1}": float(v) for i, v in enumerate(p)})
    return fields


@dataclass
class _Fix:
    t: float  # monotonic arrival
    value: tuple[float, ...]


class MavsdkMission:
    """One MAVSDK instance, its autopilot system and the plugins the mission needs; close() ends it."""

    def __init__(self, url: str, autopilot: str, *, discover_s: float = 30.0):
        try:
            import mavsdk
        except ImportError as exc:  # the `mavsdk` extra
            raise FlightError(f"--mission mavsdk needs the mavsdk package: {exc}") from exc
        _route_mavsdk_log()
        self.autopilot = autopilot
        self._lock = threading.Lock()
        self.texts: list[tuple[float, str]] = []
        self._local: _Fix | None = None
        self._global: _Fix | None = None
        self._homes: list[tuple[float, float]] = []  # (t, home AMSL) as they come
        self._home: tuple[float, float, float] | None = None
        self.ground_down = 0.0
        cfg = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
        self._mavsdk = mavsdk.Mavsdk(cfg)
        cfg.destroy()
        try:
            self._connect(url, discover_s)
        except BaseException:
            self.close()
            raise

    def _connect(self, url: str, discover_s: float) -> None:
        """Open `url`, wait for the autopilot, create the plugins and subscribe to what the steps use."""
        from mavsdk import ConnectionResult
        from mavsdk.plugins.action import Action
        from mavsdk.plugins.mavlink_direct import MavlinkDirect
        from mavsdk.plugins.telemetry import Telemetry

        res = self._mavsdk.add_any_connection(url)
        if res != ConnectionResult.SUCCESS:
            raise FlightError(f"MAVSDK could not open {url}: {res.name}")
        t0 = time.monotonic()
        self.system = self._mavsdk.first_autopilot(discover_s)
        if self.system is None:
            raise FlightError(f"MAVSDK found no autopilot on {url} in {discover_s:.0f} s")
        self.discovery_s = round(time.monotonic() - t0, 2)
        self.sysid = self.system.get_system_id()
        self.action = Action(self.system)
        self.telemetry = Telemetry(self.system)
        self.direct = MavlinkDirect(self.system)
        self.telemetry.subscribe_status_text(self._on_text)
        self.telemetry.subscribe_position_velocity_ned(self._on_local)
        self.telemetry.subscribe_position(self._on_global)
        self.telemetry.subscribe_home(self._on_home)
        for rate in (self.telemetry.set_rate_position_velocity_ned, self.telemetry.set_rate_position):
            try:
                rate(10.0)
            except Exception as exc:  # the link's default rate then
                log.warning("MAVSDK set rate: %s", exc)

    def close(self) -> None:
        if self._mavsdk is not None:
            self._mavsdk.destroy()
            self._mavsdk = None

    # --- telemetry (MAVSDK's callback thread) -----------------------------------------------------
    def _on_text(self, st: Any, _ud: Any) -> None:
        with self._lock:
            self.texts.append((time.monotonic(), st.text))

    def _on_local(self, pv: Any, _ud: Any) -> None:
        p = pv.position
        with self._lock:
            self._local = _Fix(time.monotonic(), (p.north_m, p.east_m, p.down_m))

    def _on_global(self, pos: Any, _ud: Any) -> None:
        with self._lock:
            self._global = _Fix(
                time.monotonic(), (pos.latitude_deg, pos.longitude_deg, pos.absolute_altitude_m)
            )

    def _on_home(self, home: Any, _ud: Any) -> None:
        now = time.monotonic()
        with self._lock:
            if not math.isnan(home.latitude_deg):
                self._home = (home.latitude_deg, home.longitude_deg, home.absolute_altitude_m)
                self._homes.append((now, home.absolute_altitude_m))

    def local(self, max_age_s: float = 1.0) -> tuple[float, float, float] | None:
        """(north, east, height above the ground taken at ready) from MAVSDK, if fresh."""
        with self._lock:
            fix = self._local
        if fix is None or time.monotonic() - fix.t > max_age_s or any(map(math.isnan, fix.value)):
            return None
        n, e, d = fix.value
        return n, e, self.ground_down - d

    def global_fix(self, max_age_s: float = 1.0) -> tuple[float, float, float] | None:
        """(lat deg, lon deg, AMSL m) from MAVSDK, if fresh."""
        with self._lock:
            fix = self._global
        if fix is None or time.monotonic() - fix.t > max_age_s or any(map(math.isnan, fix.value)):
            return None
        return fix.value  # type: ignore[return-value]

    def text_seen(self, needle: str) -> bool:
        with self._lock:
            return any(needle in text for _, text in self.texts)

    # --- the mission steps ----------------------------------------------------------------------
    def wait_ready(self, timeout_s: float = 120.0) -> None:
        """ArduPilot: 'EKF3 IMU0 is using GPS' and a home; PX4: home, global and local position, and
        the home altitude held for 4 s. Then the current local z is the ground."""
        if self.autopilot == "ardupilot":
            _wait("'EKF3 IMU0 is using GPS' (MAVSDK)", lambda: self.text_seen("is using GPS"), timeout_s)
        else:

            def ready() -> bool:
                h = self.telemetry.health()
                with self._lock:
                    homes = list(self._homes)
                return (
                    h.is_global_position_ok
                    and h.is_local_position_ok
                    and settled(homes, time.monotonic(), 4.0, HOME_SETTLE_TOL_M)
                )

            _wait("PX4 position, home and a settled home altitude (MAVSDK)", ready, timeout_s)
        _wait(
            "home and local position (MAVSDK)",
            lambda: self._home is not None and self.local() is not None,
            30,
        )
        with self._lock:
            self.ground_down = self._local.value[2] if self._local else 0.0

    def arm(self, timeout_s: float = 60.0) -> None:
        """Action.arm(), retried every 2 s: pre-arm checks pass a little after the GPS is in use."""
        end = time.monotonic() + timeout_s
        while True:
            try:
                self.action.arm()
                return
            except Exception as exc:  # ActionError: COMMAND_DENIED while pre-arm checks fail
                if time.monotonic() > end:
                    raise FlightError(f"MAVSDK arming refused for {timeout_s:.0f} s: {exc}") from exc
                time.sleep(2.0)

    def take_off(self, alt_m: float, timeout_s: float = 60.0) -> None:
        """Action.set_takeoff_altitude + Action.takeoff (ArduPilot: GUIDED + NAV_TAKEOFF; PX4:
        MIS_TAKEOFF_ALT + AUTO.TAKEOFF); wait until within 0.6 m of `alt_m`."""
        _call(self.action.set_takeoff_altitude, float(alt_m))
        _call(self.action.takeoff)
        _wait(
            f"climb to {alt_m} m (MAVSDK)", lambda: (self.local() or (0, 0, 0.0))[2] > alt_m - 0.6, timeout_s
        )

    def fly_to(self, north: float, east: float, alt_m: float, timeout_s: float = 60.0) -> None:
        """Action.goto_location to the local point (DO_REPOSITION); resent every 10 s until within
        0.5 m horizontally and 0.8 m vertically."""
        end = time.monotonic() + timeout_s
        while True:
            here, fix = self.local(), self.global_fix()
            if here is None or fix is None:
                raise FlightError("no fresh MAVSDK position to fly to the start point from")
            lat, lon, amsl = global_target(fix, here, (north, east, alt_m))
            _call(self.action.goto_location, lat, lon, amsl, math.nan)
            resend = time.monotonic() + 10.0
            while time.monotonic() < min(resend, end):
                p = self.local()
                if p and math.hypot(p[0] - north, p[1] - east) < 0.5 and abs(p[2] - alt_m) < 0.8:
                    return
                time.sleep(0.2)
            if time.monotonic() >= end:
                raise FlightError("timed out flying to the start point (MAVSDK)")

    def land(self, precision: bool) -> None:
        """ArduPilot: Action.land() (LAND, precise when PLND_ENABLED=1 and targets come); PX4:
        AUTO.PRECLAND through MavlinkDirect when `precision`, else Action.land()."""
        if self.autopilot == "px4" and precision:
            self.set_mode(PX4_PRECLAND, "PRECLAND")
            return
        from mavsdk.plugins.telemetry import FlightMode

        _call(self.action.land)
        _wait("flight mode LAND (MAVSDK)", lambda: self.telemetry.flight_mode() == FlightMode.LAND, 5.0)

    def set_mode(self, params: tuple[float, ...], name: str) -> None:
        """MAV_CMD_DO_SET_MODE through MavlinkDirect.send_command (retransmits until the final ACK)."""
        from mavsdk.plugins.mavlink_direct import MavlinkMessage

        msg = MavlinkMessage(
            message_name="COMMAND_LONG",
            target_system_id=self.sysid,
            target_component_id=1,
            fields_json=json.dumps(set_mode_command(self.sysid, params)),
        )
        try:
            ack = self.direct.send_command(msg)
        except Exception as exc:  # MavlinkDirectError: no final ACK
            raise FlightError(f"mode {name} (MAVSDK MavlinkDirect): {exc}") from exc
        result = json.loads(ack.fields_json or "{}").get("result")
        if result != 0:
            raise FlightError(f"mode {name} refused (MAVSDK, ack {result})")


def _call(fn: Callable, *args) -> None:
    """A blocking MAVSDK Action call; its ActionError as a FlightError."""
    try:
        fn(*args)
    except Exception as exc:
        raise FlightError(f"MAVSDK {getattr(fn, '__name__', fn)}: {exc}") from exc


def _wait(what: str, cond: Callable[[], bool], timeout_s: float) -> None:
    wait_until(what, cond, timeout_s, poll_s=0.1)


_LOG_ROUTED = False


def _route_mavsdk_log() -> None:
    """libcmavsdk's own log lines into this module's logger (debug), instead of stderr."""
    global _LOG_ROUTED
    if _LOG_ROUTED:
        return
    from mavsdk import LogLevel, log_subscribe

    levels = {LogLevel.DEBUG: logging.DEBUG, LogLevel.INFO: logging.DEBUG, LogLevel.WARN: logging.INFO}

    def handler(level, message, _file, _line) -> bool:
        log.log(levels.get(level, logging.WARNING), "mavsdk: %s", message)
        return True

    log_subscribe(handler)
    _LOG_ROUTED = True
