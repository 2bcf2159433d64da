"""The service speaks systemd's notify protocol: READY=1, WATCHDOG=1 while it runs, STOPPING=1, and exit 1
when one of its tasks dies (so systemd's Restart=on-failure restarts it).

$NOTIFY_SOCKET is a local AF_UNIX datagram socket of the test, as systemd would give one; the Service
runs on its own thread and event loop (the same process, so WATCHDOG_PID is ours).
"""

from __future__ import annotations

import asyncio
import os
import socket
import threading
import time
from collections.abc import Iterator

import pytest

from payload.config import load_config
from payload.service import app
from payload.service import health as hl
from tests.fakes.service import META, FakeRecipe, SwitchableSource


@pytest.fixture
def notify_socket(tmp_path, monkeypatch) -> Iterator[socket.socket]:
    path = str(tmp_path / "notify")
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as srv:
        srv.bind(path)
        srv.settimeout(0.05)
        monkeypatch.setenv("NOTIFY_SOCKET", path)
        monkeypatch.setenv("WATCHDOG_USEC", "200000")  # WatchdogSec=0.2 s: pings every 0.1 s
        monkeypatch.setenv("WATCHDOG_PID", str(os.getpid()))
        yield srv


def _drain(srv: socket.socket, into: list[str]) -> None:
    while True:
        try:
            into.append(srv.recv(256).decode())
        except TimeoutError:
            return


def _start(**overrides: str) -> tuple[app.Service, threading.Thread, list[int]]:
    items = {"camera.source": "/dev/video-test", "service.status_period_s": "0.2", **overrides}
    cam = SwitchableSource(fps=10)
    svc = app.Service(load_config(None, list(items.items())), recipes=[FakeRecipe()], meta=META,
                      source_opener=lambda: cam)  # fmt: skip
    code: list[int] = []
    th = threading.Thread(
        target=lambda: code.append(asyncio.run(svc.run(install_signals=False))), daemon=True
    )
    th.start()
    return svc, th, code


def _wait_for(srv: socket.socket, got: list[str], cond, timeout: float = 30.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        _drain(srv, got)
        if cond(got):
            return True
    return False


def test_ready_watchdog_while_healthy_and_stopping(notify_socket):
    got: list[str] = []
    svc, th, code = _start()
    try:
        assert _wait_for(notify_socket, got, lambda g: "READY=1" in g), got
        # pings keep coming while it runs (counted, not timed: a loaded machine may slow them down)
        assert _wait_for(notify_socket, got, lambda g: g.count("WATCHDOG=1") >= 5), got
        assert th.is_alive() and not code
    finally:
        svc._loop.call_soon_threadsafe(svc.stop)
        th.join(10)
    assert not th.is_alive() and code == [0]
    _drain(notify_socket, got)
    assert got[-1] == "STOPPING=1" and got.count("STOPPING=1") == 1
    assert got[0] == "READY=1" and got.count("READY=1") == 1
    assert "READY=1" not in got[got.index("STOPPING=1") :]


def test_a_task_that_dies_stops_the_service_with_exit_1(notify_socket, monkeypatch):
    """The health task's reader raising (a bug, not a fault it handles) ends the run with code 1."""
    calls = []

    def broken_pi_status():
        calls.append(1)
        raise RuntimeError("boom")

    monkeypatch.setattr(hl, "pi_status", broken_pi_status)
    got: list[str] = []
    _, th, code = _start()
    th.join(60)
    assert not th.is_alive(), "the service kept running with a dead task"
    assert calls and code == [1]
    _drain(notify_socket, got)
    assert "READY=1" in got and got[-1] == "STOPPING=1"
