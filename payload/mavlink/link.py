"""The one pymavlink connection: MAVLink 2 always, compid 191, sysid latched from the autopilot, reconnects.

One reader thread blocks in `recv_match` with a short timeout and hands every message to `on_message`
(called on that thread: marshal to asyncio with `loop.call_soon_threadsafe`). Writers go through `send`,
which serialises access to the pymavlink object with a lock (it is not thread-safe).
"""

from __future__ import annotations

import contextlib
import logging
import os
import threading
import time
from collections.abc import Callable
from typing import Any

from payload.mavlink.connection import ConnectionSpec
from payload.mavlink.messages import COMPID_ONBOARD_COMPUTER

log = logging.getLogger(__name__)

MAV_AUTOPILOT_INVALID = 8
MAV_TYPE_GCS = 6
MAV_TYPE_ONBOARD_CONTROLLER = 18


def mavutil_v2() -> Any:
    """pymavlink's mavutil with the MAVLink 2 ardupilotmega dialect selected (process-global)."""
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil

    if mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0" or mavutil.current_dialect != "ardupilotmega":
        mavutil.set_dialect("ardupilotmega")
    return mavutil


def is_autopilot_heartbeat(msg: Any) -> bool:
    """A HEARTBEAT from a flight controller (not a GCS, not another onboard computer)."""
    return (
        msg.get_type() == "HEARTBEAT"
        and msg.autopilot != MAV_AUTOPILOT_INVALID
        and msg.type not in (MAV_TYPE_GCS, MAV_TYPE_ONBOARD_CONTROLLER)
    )


class MavLink:
    """Owns the connection; reopens it with back-off on errors; latches the autopilot's system id."""

    def __init__(
        self,
        spec: ConnectionSpec,
        on_message: Callable[[Any], None],
        *,
        source_component: int = COMPID_ONBOARD_COMPUTER,
        system_id: int = 0,
        on_state: Callable[[str, str], None] | None = None,
        backoff_s: tuple[float, float] = (0.5, 5.0),
    ) -> None:
        self.spec = spec
        self.on_message = on_message
        self.on_state = on_state or (lambda state, detail: None)
        self.source_component = source_component
        self.fixed_system = system_id
        self.system_id = system_id or 1  # until latched
        self.target_component = 1
        self.latched = bool(system_id)
        self.backoff_s = backoff_s
        self.state = "closed"
        self.sent = 0
        self.received = 0
        self._conn: Any = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # lifecycle ---------------------------------------------------------------------------------
    def start(self) -> None:
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="mavlink-rx", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 1.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
        self._close()
        self._set_state("closed", "stopped")

    def _set_state(self, state: str, detail: str) -> None:
        if state != self.state:
            self.state = state
            self.on_state(state, detail)

    def _open(self) -> bool:
        mavutil = mavutil_v2()
        device, kwargs = self.spec.pymavlink_args()
        try:
            conn = mavutil.mavlink_connection(
                device,
                source_system=self.system_id,
                source_component=self.source_component,
                dialect="ardupilotmega",
                autoreconnect=False,
                **kwargs,
            )
        except Exception as exc:  # serial.SerialException, OSError, socket errors: all mean "not now"
            self._set_state("down", f"cannot open {self.spec}: {exc}")
            return False
        conn.mav.srcSystem = self.system_id
        with self._lock:
            self._conn = conn
        self._set_state("open", f"opened {self.spec}")
        return True

    def _close(self) -> None:
        with self._lock:
            conn, self._conn = self._conn, None
        if conn is not None:
            with contextlib.suppress(Exception):  # a broken port may fail to close; it is gone anyway
                conn.close()

    def _run(self) -> None:
        delay = self.backoff_s[0]
        while not self._stop.is_set():
            if self._conn is None and not self._open():
                self._stop.wait(delay)
                delay = min(delay * 2, self.backoff_s[1])
                continue
            delay = self.backoff_s[0]
            try:
                msg = self._conn.recv_match(blocking=True, timeout=0.2)
            except Exception as exc:
                if self._stop.is_set():
                    break
                self._close()
                self._set_state("down", f"{self.spec}: {exc}; reconnecting")
                self._stop.wait(delay)
                continue
            if msg is None or msg.get_type() == "BAD_DATA":
                continue
            self.received += 1
            if is_autopilot_heartbeat(msg):
                self._latch(msg)
            try:
                self.on_message(msg)
            except Exception:
                log.exception("mavlink: message handler failed on %s", msg.get_type())

    def _latch(self, msg: Any) -> None:
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        if not self.latched:
            self.system_id, self.latched = sysid, True
            log.info("mavlink: autopilot is system %d component %d", sysid, compid)
        if sysid == self.system_id:
            self.target_component = compid
            with self._lock:
                if self._conn is not None:
                    self._conn.mav.srcSystem = self.system_id

    # sending -----------------------------------------------------------------------------------
    def send(self, msg: Any) -> bool:
        """Pack and write one message; False when there is no open connection or the write failed."""
        with self._lock:
            conn = self._conn
            if conn is None:
                return False
            try:
                conn.mav.send(msg)
            except Exception as exc:
                log.debug("mavlink: send failed: %s", exc)
                err = exc
            else:
                self.sent += 1
                return True
        self._close()
        self._set_state("down", f"{self.spec}: write failed ({err}); reconnecting")
        return False

    def wait_stopped(self, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while self._thread is not None and self._thread.is_alive() and time.monotonic() < end:
            time.sleep(0.01)
        return self._thread is None or not self._thread.is_alive()
