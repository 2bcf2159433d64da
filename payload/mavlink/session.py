"""The autopilot session of the live service: receive, telemetry rates, heartbeat, TIMESYNC, STATUSTEXT.

`MavlinkSession` owns the link and everything learnt from it (telemetry, reboot detection, the
TIMESYNC estimate, which SET_MESSAGE_INTERVAL requests are still due). The service runs its two
tasks (`rx_task`, `link_task`) and asks `link_up()` before sending a target.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable
from typing import Any

from payload.config import MavlinkConfig
from payload.mavlink import messages as mm
from payload.mavlink.announce import Announcer
from payload.mavlink.connection import ConnectionSpec
from payload.mavlink.link import MavLink, is_autopilot_heartbeat
from payload.mavlink.telemetry import RebootDetector, Telemetry
from payload.mavlink.timesync import TimesyncEstimator

log = logging.getLogger("payload.service")

HEARTBEAT_TIMEOUT_S = 3.0
INTERVAL_RETRY_S = 1.0
INTERVAL_TRIES = 5
TIMESYNC_PERIOD_S = 1.0
BOOT_MS_MESSAGES = ("ATTITUDE", "GLOBAL_POSITION_INT", "SYSTEM_TIME", "LOCAL_POSITION_NED")
# Who may tell us what: the vehicle's state and its rangefinder come from the autopilot's own
# component only; a gimbal's attitude from the autopilot (its mount driver) or a gimbal component.
VEHICLE_STATE_MESSAGES = (
    "ATTITUDE",
    "GLOBAL_POSITION_INT",
    "LOCAL_POSITION_NED",
    "DISTANCE_SENSOR",
    "MOUNT_STATUS",
)
GIMBAL_MESSAGES = ("GIMBAL_DEVICE_ATTITUDE_STATUS",)
GIMBAL_COMPONENTS = frozenset({154, 171, 172, 173, 174, 175})  # MAV_COMP_ID_GIMBAL, GIMBAL2..6
RX_QUEUE = 1000


def put_drop_oldest(q: asyncio.Queue, item: Any) -> bool:
    """Put into a bounded queue, dropping the oldest item when full; True if something was dropped."""
    dropped = False
    if q.full():
        q.get_nowait()
        dropped = True
    q.put_nowait(item)
    return dropped


class MavlinkSession:
    """One autopilot link and what it told us. `system_state()` gives the HEARTBEAT's health."""

    def __init__(
        self,
        cfg: MavlinkConfig,
        announcer: Announcer,
        system_state: Callable[[], str],
        *,
        clock_ns: Callable[[], int] = time.monotonic_ns,
        telemetry: Telemetry | None = None,
    ) -> None:
        self.cfg = cfg
        self.announcer = announcer
        self.system_state = system_state
        self.clock_ns = clock_ns
        self.telemetry = telemetry if telemetry is not None else Telemetry()
        self.reboot = RebootDetector(HEARTBEAT_TIMEOUT_S)
        self.timesync = TimesyncEstimator()
        self.link: MavLink | None = None
        self._interval_acks: set[int] = set()
        self._interval_due: dict[int, int] = {}  # message id -> tries left
        self._interval_next = 0.0
        self.interval_requests = 0  # how many SET_MESSAGE_INTERVAL commands were sent (for tests/status)
        self._rx: asyncio.Queue | None = None

    # lifecycle ---------------------------------------------------------------------------------
    def start(self, spec: ConnectionSpec, threadsafe: Callable[..., None]) -> None:
        """Open the link (its reader thread hands messages to the loop through `threadsafe`)."""
        self._rx = asyncio.Queue(maxsize=RX_QUEUE)
        self.link = MavLink(
            spec,
            lambda m: threadsafe(self._rx_put, m),
            source_component=self.cfg.source_component,
            system_id=self.cfg.target_system,
            on_state=lambda s, d: threadsafe(self._on_link_state, s, d),
        )
        self.link.start()

    def goodbye(self) -> None:
        """The last HEARTBEAT (POWEROFF) on the way out."""
        if self.link is not None and self.link.state == "open":
            self.link.send(mm.heartbeat("stopping"))

    def stop(self, timeout: float = 0.5) -> None:
        if self.link is not None:
            self.link.stop(timeout)

    # state -------------------------------------------------------------------------------------
    def link_up(self, now_s: float | None = None) -> bool:
        """The link is open and the autopilot's heartbeat is fresh."""
        age = self.reboot.heartbeat_age(time.monotonic() if now_s is None else now_s)
        return (
            self.link is not None
            and self.link.state == "open"
            and age is not None
            and age <= HEARTBEAT_TIMEOUT_S
        )

    def link_state(self) -> str:
        """none | closed | down | waiting | up | lost (for health)."""
        if self.link is None:
            return "none"
        if self.link.state != "open":
            return self.link.state
        age = self.reboot.heartbeat_age(time.monotonic())
        if age is None:
            return "waiting"
        return "up" if age <= HEARTBEAT_TIMEOUT_S else "lost"

    def _on_link_state(self, state: str, detail: str) -> None:
        (log.warning if state == "down" else log.info)("mavlink: %s", detail)

    def _rx_put(self, msg: Any) -> None:
        put_drop_oldest(self._rx, msg)

    # receive -----------------------------------------------------------------------------------
    def _request_intervals(self, why: str) -> None:
        log.info("mavlink: requesting telemetry rates (%s)", why)
        ids = list(mm.TELEMETRY_MESSAGES)
        self._interval_acks.clear()
        self._interval_due = dict.fromkeys(ids, INTERVAL_TRIES)
        self._interval_next = 0.0

    def _on_reboot(self, why: str) -> None:
        log.warning("mavlink: autopilot %s", why)
        self.timesync.reset()
        self.telemetry.clear()
        self._request_intervals(why)

    def handle(self, msg: Any) -> None:
        """Take one received message: TIMESYNC, heartbeat/reboot, interval acks, telemetry."""
        link = self.link
        now_ns = self.clock_ns()
        kind = msg.get_type()
        if kind == "TIMESYNC":
            if msg.tc1 == 0:
                link.send(mm.timesync_reply(now_ns, msg.ts1))
            elif (msg.get_srcSystem(), msg.get_srcComponent()) == (link.system_id, link.target_component):
                # TIMESYNC has no target: a GCS or another companion may answer our request too
                self.timesync.on_reply(msg.tc1, msg.ts1, now_ns)
            return
        if msg.get_srcSystem() != link.system_id:
            return
        if is_autopilot_heartbeat(msg):
            first = self.reboot.heartbeat_age(time.monotonic()) is None
            if self.reboot.on_heartbeat(time.monotonic()):
                self._on_reboot("heartbeat returned after a gap")
            elif first:
                self._request_intervals("autopilot found")
            if msg.get_srcComponent() == link.target_component:
                self.telemetry.update(msg, now_ns)  # its mode: where a landing began (divert limit)
            return
        if kind == "HEARTBEAT":
            return  # a GCS's, a companion's or a camera's: says nothing about the vehicle's mode
        if (
            kind in BOOT_MS_MESSAGES
            and msg.get_srcComponent() == link.target_component
            and self.reboot.on_time_boot_ms(int(msg.time_boot_ms))
        ):
            self._on_reboot("rebooted (time_boot_ms went backwards)")
        if kind == "COMMAND_ACK" and msg.command == mm.mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            if msg.result == mm.mav.MAV_RESULT_ACCEPTED:
                # an ack does not say which message it was for; the oldest outstanding request is acked
                pending = sorted(set(self._interval_due) - self._interval_acks)
                if pending:
                    self._interval_acks.add(pending[0])
                    self._interval_due.pop(pending[0], None)
            return
        comp = msg.get_srcComponent()
        if kind in VEHICLE_STATE_MESSAGES and comp != link.target_component:
            return  # e.g. a MAVLink gimbal's own ATTITUDE: not the vehicle's attitude
        if kind in GIMBAL_MESSAGES and comp != link.target_component and comp not in GIMBAL_COMPONENTS:
            return  # another onboard component posing as the gimbal
        self.telemetry.update(msg, now_ns)

    async def rx_task(self) -> None:
        while True:
            msg = await self._rx.get()
            self.handle(msg)

    # housekeeping ------------------------------------------------------------------------------
    def _send_due_intervals(self, now: float) -> None:
        if not self._interval_due or now < self._interval_next or not self.link_up(now):
            return
        link = self.link
        interval_us = 1e6 / self.cfg.telemetry_hz
        for mid, left in list(self._interval_due.items()):
            link.send(mm.set_message_interval(link.system_id, link.target_component, mid, interval_us))
            self.interval_requests += 1
            if left <= 1:
                self._interval_due.pop(mid)  # not supported by this autopilot, most likely
            else:
                self._interval_due[mid] = left - 1
        self._interval_next = now + INTERVAL_RETRY_S

    async def link_task(self, on_state: Callable[[str], None]) -> None:
        """HEARTBEAT, our TIMESYNC requests, due intervals and STATUSTEXT; `on_state(link_state())`."""
        period = 1.0 / self.cfg.heartbeat_hz
        next_hb = next_ts = 0.0
        while True:
            now = time.monotonic()
            link = self.link
            if now >= next_hb:
                link.send(mm.heartbeat(self.system_state()))
                next_hb = now + period
            if link.latched and now >= next_ts and self.link_up(now):
                ts = self.clock_ns()
                self.timesync.sent(ts)
                link.send(mm.timesync_request(ts))
                next_ts = now + TIMESYNC_PERIOD_S
            self._send_due_intervals(now)
            if self.link_up(now):
                for severity, text in self.announcer.due(now):
                    link.send(mm.statustext(severity, text))
            on_state(self.link_state())
            await asyncio.sleep(min(0.2, period))
