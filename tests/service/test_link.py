"""MavLink over a pseudo-terminal (the serial path) and over UDP: v2 framing, sysid latch, reconnects."""

from __future__ import annotations

import os
import pty
import select
import threading
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

import tests.fakes.autopilot  # noqa: F401  (selects the MAVLink 2 dialect for the test-side parser)
from payload.mavlink import messages as mm
from payload.mavlink.connection import parse_connection
from payload.mavlink.link import MavLink


class PtyAutopilot:
    """The far end of a pty pair, speaking raw MAVLink 2 as system 7 (an FC with a changed SYSID)."""

    def __init__(self) -> None:
        self.master, slave = pty.openpty()
        self.path = os.ttyname(slave)
        os.close(slave)  # pyserial opens it by name
        self.mav = mav.MAVLink(None, srcSystem=7, srcComponent=1)
        self.parser = mav.MAVLink(None)
        self.got: list = []
        self.raw: list[bytes] = []

    def send(self, msg) -> None:
        os.write(self.master, msg.pack(self.mav))

    def pump(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            r, _, _ = select.select([self.master], [], [], 0.02)
            if r:
                data = os.read(self.master, 4096)
                self.raw.append(data)
                for m in self.parser.parse_buffer(data) or []:
                    self.got.append(m)


def _wait(cond, timeout=30.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.02)
    return False


def test_serial_link_over_a_pty_latches_sysid_and_speaks_mavlink2():
    fc = PtyAutopilot()
    received, states = [], []
    link = MavLink(
        parse_connection(f"{fc.path}:921600"), received.append, on_state=lambda s, d: states.append((s, d))
    )
    link.start()
    try:
        assert _wait(lambda: link.state == "open")
        fc.send(mav.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3))
        fc.send(mav.MAVLink_attitude_message(1000, 0.1, 0.2, 0.3, 0, 0, 0))
        assert _wait(lambda: len(received) >= 2)
        assert link.system_id == 7 and link.latched  # latched from the autopilot's heartbeat
        assert link.send(mm.landing_target_angles(1_000_000, "BODY_FRD", 0.1, -0.1))
        fc.pump(0.3)
        lt = [m for m in fc.got if m.get_type() == "LANDING_TARGET"]
        assert lt and lt[0].get_srcSystem() == 7 and lt[0].get_srcComponent() == 191
        assert fc.raw[0][0] == 0xFD
    finally:
        link.stop()
        os.close(fc.master)


def test_dead_serial_port_degrades_names_the_port_and_retries():
    states = []
    link = MavLink(
        parse_connection("/dev/ttyDOESNOTEXIST9:921600"),
        lambda m: None,
        on_state=lambda s, d: states.append((s, d)),
        backoff_s=(0.05, 0.1),
    )
    link.start()
    try:
        assert _wait(lambda: states)
        assert states[0][0] == "down" and "/dev/ttyDOESNOTEXIST9" in states[0][1]
        assert not link.send(mm.heartbeat("active"))  # nothing to send on, no exception
        time.sleep(0.3)
        assert link.state == "down" and len(states) == 1  # state changes only, not every retry
    finally:
        link.stop()


def test_serial_port_vanishing_reconnects_when_it_returns(tmp_path):
    """The port is a stable name (like /dev/serial/by-id/...) for whichever pty is plugged in now."""
    port = tmp_path / "ttyFC"
    fc = PtyAutopilot()
    port.symlink_to(fc.path)
    states, received = [], []
    link = MavLink(parse_connection(f"{port}:921600"), received.append,
                   on_state=lambda s, d: states.append(s), backoff_s=(0.05, 0.1))  # fmt: skip
    link.start()
    back = None
    try:
        assert _wait(lambda: link.state == "open")
        os.close(fc.master)  # the cable is pulled: reads fail
        assert _wait(lambda: "down" in states)
        port.unlink()
        back = PtyAutopilot()  # plugged in again (a new pty behind the same name)
        port.symlink_to(back.path)
        assert _wait(lambda: states[-1] == "open" and link.state == "open", timeout=10), states
        assert states.index("down") < len(states) - 1
        back.send(mav.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3))
        assert _wait(lambda: any(m.get_type() == "HEARTBEAT" for m in received))  # traffic flows again
        assert link.send(mm.heartbeat("active"))
        back.pump(0.3)
        assert any(m.get_type() == "HEARTBEAT" for m in back.got)  # and goes out on the new port
    finally:
        link.stop()
        if back is not None:
            os.close(back.master)


@pytest.mark.parametrize("n", [50])
def test_concurrent_senders_do_not_interleave(n):
    fc = PtyAutopilot()
    link = MavLink(parse_connection(f"{fc.path}:921600"), lambda m: None)
    link.start()
    try:
        assert _wait(lambda: link.state == "open")

        def burst():
            for i in range(n):
                link.send(mm.landing_target_angles(1 + i, "BODY_FRD", 0.1, 0.1))

        threads = [threading.Thread(target=burst) for _ in range(3)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        fc.pump(0.5)
        assert sum(m.get_type() == "LANDING_TARGET" for m in fc.got) == 3 * n
        assert not [m for m in fc.got if m.get_type() == "BAD_DATA"]
    finally:
        link.stop()
        os.close(fc.master)
