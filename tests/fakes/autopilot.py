"""A simulated autopilot on 127.0.0.1, written on pymavlink's mavutil directly (not on payload's link).

System 1 component 1, `udpin` (it speaks once it has heard a packet, as a real UDP endpoint would).
It streams HEARTBEAT (1 Hz), ATTITUDE (50 Hz), GIMBAL_DEVICE_ATTITUDE_STATUS and DISTANCE_SENSOR
(10 Hz), sends TIMESYNC requests, answers TIMESYNC and acks SET_MESSAGE_INTERVAL, records everything
it receives with its arrival time, and can reboot (boot clock restarts) or drop the link.
"""

from __future__ import annotations

import math
import os
import threading
import time
from dataclasses import dataclass, field
from typing import Any

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil

mavutil.set_dialect("ardupilotmega")
mav = mavutil.mavlink


@dataclass
class Received:
    msg: Any
    t: float  # monotonic arrival, seconds
    fc_us: int  # arrival on the autopilot's boot clock, us
    raw: bytes


@dataclass
class SimAutopilot:
    port: int
    gimbal_pitch_deg: float | None = None  # stream GIMBAL_DEVICE_ATTITUDE_STATUS at this pitch too
    height_m: float = 12.0
    attitude: tuple[float, float, float] = (0.0, 0.0, 0.0)
    received: list[Received] = field(default_factory=list)
    heartbeats_on: bool = True
    _boot: float = field(default_factory=time.monotonic)
    _stop: threading.Event = field(default_factory=threading.Event)
    _down: threading.Event = field(default_factory=threading.Event)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def __post_init__(self) -> None:
        self._open()
        self._thread = threading.Thread(target=self._run, daemon=True, name="sim-fc")

    def _open(self) -> None:
        self.conn = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{self.port}", source_system=1, source_component=1, dialect="ardupilotmega"
        )
        self.heard = False

    def __enter__(self) -> SimAutopilot:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(2)
        self.conn.close()

    def boot_ms(self) -> int:
        return int((time.monotonic() - self._boot) * 1000)

    def reboot(self) -> None:
        """The boot clock restarts (time_boot_ms goes backwards); the link stays up."""
        self._boot = time.monotonic()

    def drop_link(self, seconds: float) -> None:
        """Close the socket for `seconds`, then reopen it on the same port (a cable pulled and replaced)."""
        self._down.set()
        time.sleep(0.05)
        with self._lock:
            self.conn.close()
        time.sleep(seconds)
        with self._lock:
            self._open()
        self._down.clear()

    def of_type(self, kind: str, since: float = 0.0) -> list[Received]:
        return [r for r in list(self.received) if r.msg.get_type() == kind and r.t >= since]

    def wait_for(
        self, kind: str, count: int = 1, timeout: float = 10.0, since: float = 0.0, cond: Any = None
    ) -> list[Received]:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            got = [r for r in self.of_type(kind, since) if cond is None or cond(r.msg)]
            if len(got) >= count:
                return got
            time.sleep(0.02)
        return [r for r in self.of_type(kind, since) if cond is None or cond(r.msg)]

    def _send_as(self, msg: Any, compid: int) -> None:
        with self._lock:
            if not self._down.is_set():
                saved = self.conn.mav.srcComponent
                self.conn.mav.srcComponent = compid
                try:
                    self.conn.mav.send(msg)
                finally:
                    self.conn.mav.srcComponent = saved

    def _send(self, msg: Any) -> None:
        with self._lock:
            if not self._down.is_set():
                self.conn.mav.send(msg)

    def _run(self) -> None:
        next_hb = next_att = next_slow = next_ts = 0.0
        while not self._stop.is_set():
            if self._down.is_set():
                time.sleep(0.01)
                continue
            with self._lock:
                try:
                    m = self.conn.recv_match(blocking=False)
                except OSError:
                    m = None
            while m is not None:
                self._on(m)
                with self._lock:
                    try:
                        m = self.conn.recv_match(blocking=False)
                    except OSError:
                        m = None
            now = time.monotonic()
            if self.heard:
                if self.heartbeats_on and now >= next_hb:
                    self._send(
                        mav.MAVLink_heartbeat_message(
                            mav.MAV_TYPE_QUADROTOR,
                            mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
                            0,
                            0,
                            mav.MAV_STATE_ACTIVE,
                            3,
                        )
                    )
                    next_hb = now + 1.0
                if now >= next_att:
                    r, p, y = self.attitude
                    self._send(mav.MAVLink_attitude_message(self.boot_ms(), r, p, y, 0, 0, 0))
                    next_att = now + 0.02
                if now >= next_slow:
                    self._send(
                        mav.MAVLink_distance_sensor_message(
                            self.boot_ms(), 20, 4000, int(self.height_m * 100), 0, 0, 25, 0
                        )
                    )
                    self._send(
                        mav.MAVLink_global_position_int_message(
                            self.boot_ms(), 0, 0, 0, int(self.height_m * 1000), 0, 0, 0, 0
                        )
                    )
                    if self.gimbal_pitch_deg is not None:  # horizon-stabilised, yaw in the vehicle frame
                        half = math.radians(self.gimbal_pitch_deg) / 2
                        q = (math.cos(half), 0.0, math.sin(half), 0.0)
                        flags = (  # ArduPilot's 44: roll and pitch locked, yaw in the vehicle frame
                            mav.GIMBAL_DEVICE_FLAGS_ROLL_LOCK
                            | mav.GIMBAL_DEVICE_FLAGS_PITCH_LOCK
                            | mav.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME
                        )
                        msg = mav.MAVLink_gimbal_device_attitude_status_message(
                            0, 0, self.boot_ms(), flags, q, 0, 0, 0, 0
                        )
                        self._send_as(msg, 154)  # from the gimbal's own component id
                    next_slow = now + 0.1
                if now >= next_ts:
                    self._send(mav.MAVLink_timesync_message(0, self._clock_ns()))
                    next_ts = now + 1.0
            time.sleep(0.005)

    def _clock_ns(self) -> int:
        return int((time.monotonic() - self._boot) * 1e9)

    def _on(self, m: Any) -> None:
        if m.get_type() == "BAD_DATA":
            return
        self.heard = True
        self.received.append(Received(m, time.monotonic(), self._clock_ns() // 1000, bytes(m.get_msgbuf())))
        kind = m.get_type()
        if kind == "TIMESYNC" and m.tc1 == 0:
            self._send(mav.MAVLink_timesync_message(self._clock_ns(), m.ts1))
        elif kind == "COMMAND_LONG" and m.command == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            self._send(mav.MAVLink_command_ack_message(m.command, mav.MAV_RESULT_ACCEPTED))
