"""A byte-transparent MAVLink tap between payload and the autopilot's companion port, on 127.0.0.1.

It forwards both directions unchanged and parses the payload->autopilot bytes to record every
LANDING_TARGET as the autopilot receives it: arrival time (monotonic), `time_usec` (payload's
monotonic capture time, the same clock on this machine, so arrival - time_usec is the age), and the
fields. TCP (ArduPilot SERIAL1) or UDP (PX4's onboard link).
"""

from __future__ import annotations

import contextlib
import selectors
import socket
import threading
import time
from dataclasses import dataclass

from payload.mavlink.link import mavutil_v2


@dataclass(frozen=True)
class TargetRecord:
    t: float  # arrival, monotonic s
    time_usec: int
    frame: int
    angle_x: float
    angle_y: float
    distance: float
    x: float
    y: float
    z: float
    position_valid: int

    @property
    def age_ms(self) -> float:
        return (self.t * 1e6 - self.time_usec) / 1e3


class MavlinkTap:
    """Listens on a free 127.0.0.1 port (`port`) for payload; connects to the autopilot on demand."""

    def __init__(self, kind: str, upstream_port: int) -> None:
        self.kind = kind
        self.upstream = ("127.0.0.1", upstream_port)
        sock_type = socket.SOCK_STREAM if kind == "tcp" else socket.SOCK_DGRAM
        self._listen = socket.socket(socket.AF_INET, sock_type)
        self._listen.bind(("127.0.0.1", 0))
        if kind == "tcp":
            self._listen.listen(1)
        self.port = int(self._listen.getsockname()[1])
        self._parser = mavutil_v2().mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self.targets: list[TargetRecord] = []
        self.payload_texts: list[tuple[float, str]] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="mavlink-tap", daemon=True)

    @property
    def payload_connection(self) -> str:
        return f"tcp:127.0.0.1:{self.port}" if self.kind == "tcp" else f"udpout:127.0.0.1:{self.port}"

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(3.0)
        self._listen.close()

    def snapshot(self) -> list[TargetRecord]:
        with self._lock:
            return list(self.targets)

    def _from_payload(self, data: bytes) -> None:
        now = time.monotonic()
        try:
            msgs = self._parser.parse_buffer(data) or []
        except Exception:
            return
        for m in msgs:
            kind = m.get_type()
            if kind == "LANDING_TARGET":
                rec = TargetRecord(
                    now,
                    int(m.time_usec),
                    int(m.frame),
                    float(m.angle_x),
                    float(m.angle_y),
                    float(m.distance),
                    float(m.x),
                    float(m.y),
                    float(m.z),
                    int(m.position_valid),
                )
                with self._lock:
                    self.targets.append(rec)
            elif kind == "STATUSTEXT":
                with self._lock:
                    self.payload_texts.append((now, m.text))

    def _run(self) -> None:
        if self.kind == "tcp":
            self._run_tcp()
        else:
            self._run_udp()

    def _run_tcp(self) -> None:
        self._listen.settimeout(0.2)
        while not self._stop.is_set():
            try:
                client, _ = self._listen.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            try:
                up = socket.create_connection(self.upstream, timeout=2.0)
            except OSError:
                client.close()
                continue
            with contextlib.closing(client), contextlib.closing(up):
                self._pump({client: up, up: client}, client)

    def _pump(self, peers: dict[socket.socket, socket.socket], payload_side: socket.socket) -> None:
        sel = selectors.DefaultSelector()
        for s in peers:
            s.setblocking(False)
            sel.register(s, selectors.EVENT_READ)
        try:
            while not self._stop.is_set():
                for key, _ in sel.select(0.2):
                    src = key.fileobj
                    try:
                        data = src.recv(65536)
                    except BlockingIOError:
                        continue
                    except OSError:
                        return
                    if not data:
                        return
                    if src is payload_side:
                        self._from_payload(data)
                    dst = peers[src]
                    dst.setblocking(True)
                    try:
                        dst.sendall(data)
                    except OSError:
                        return
                    finally:
                        dst.setblocking(False)
        finally:
            sel.close()

    def _run_udp(self) -> None:
        up = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        up.bind(("127.0.0.1", 0))
        payload_addr = None
        sel = selectors.DefaultSelector()
        sel.register(self._listen, selectors.EVENT_READ)
        sel.register(up, selectors.EVENT_READ)
        try:
            while not self._stop.is_set():
                for key, _ in sel.select(0.2):
                    try:
                        data, addr = key.fileobj.recvfrom(65536)
                    except OSError:
                        continue
                    if key.fileobj is self._listen:
                        payload_addr = addr
                        self._from_payload(data)
                        with contextlib.suppress(OSError):
                            up.sendto(data, self.upstream)
                    elif payload_addr is not None:
                        with contextlib.suppress(OSError):
                            self._listen.sendto(data, payload_addr)
        finally:
            sel.close()
            up.close()
