"""The harness's parts without an autopilot: the MAVLink tap, process control and ports, the metrics,
the command line's errors."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import threading
import time
from types import SimpleNamespace

import pytest

from payload.mavlink.link import mavutil_v2
from tools.sim import procs
from tools.sim.metrics import aggregate, landing_metrics, stream_stats
from tools.sim.scene import bright_pad_scene
from tools.sim.tap import MavlinkTap, TargetRecord
from tools.sim.vehicle import FlightError, VehicleLink


def _landing_target_bytes(time_usec: int) -> bytes:
    mav = mavutil_v2().mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    msg = mav.landing_target_encode(
        time_usec, 0, 12, 0.1, -0.2, 9.5, 0.0, 0.0, 0.0, 0.0, 0.0, [1, 0, 0, 0], 3, 0
    )
    return msg.pack(mav)


def test_tcp_tap_forwards_both_ways_unchanged_and_records_targets():
    upstream = socket.socket()
    upstream.bind(("127.0.0.1", 0))
    upstream.listen(1)
    tap = MavlinkTap("tcp", upstream.getsockname()[1])
    tap.start()
    try:
        client = socket.create_connection(("127.0.0.1", tap.port), timeout=3)
        upstream.settimeout(3)
        server, _ = upstream.accept()
        t_capture = time.monotonic_ns() // 1000 - 40_000
        data = _landing_target_bytes(t_capture) + b"\x00junk"
        client.sendall(data)
        got = b""
        while len(got) < len(data):
            got += server.recv(4096)
        assert got == data
        server.sendall(b"reply")
        assert client.recv(16) == b"reply"
        deadline = time.monotonic() + 2
        while not tap.snapshot() and time.monotonic() < deadline:
            time.sleep(0.01)
        (rec,) = tap.snapshot()
        assert rec.frame == 12 and rec.angle_x == pytest.approx(0.1) and rec.distance == pytest.approx(9.5)
        assert 40 <= rec.age_ms < 1000
        client.close()
        server.close()
    finally:
        tap.stop()
        upstream.close()


def test_pick_instance_skips_busy_ports():
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    port = busy.getsockname()[1]
    try:
        n = procs.pick_instance(lambda k: [(port if k == 1 else 0, socket.SOCK_STREAM)], first=1, last=2)
        assert n == 2
    finally:
        busy.close()


def test_stop_ends_the_whole_process_group(tmp_path):
    """A child that ignores SIGTERM and has a grandchild: both are gone after stop()."""
    script = (
        "import signal, subprocess, sys, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); "
        "p = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)']); "
        "print(p.pid, flush=True); time.sleep(60)"
    )
    proc = procs.spawn([sys.executable, "-c", script], cwd=tmp_path, log_path=tmp_path / "log")
    deadline = time.monotonic() + 10
    while not (tmp_path / "log").read_text().strip() and time.monotonic() < deadline:
        time.sleep(0.05)
    grandchild = int((tmp_path / "log").read_text().split()[0])
    procs.stop(proc, timeout_s=0.5)
    assert proc.returncode is not None
    deadline = time.monotonic() + 5
    while _alive(grandchild) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _alive(grandchild)


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGHUP"])
def test_a_terminated_harness_stops_its_children(tmp_path, sig):
    """SIGTERM (a job manager, a CI timeout) or SIGHUP (a closed terminal) to the harness: the
    processes it spawned (SITL, payload run) stop with it instead of running on."""
    script = (
        "import sys, time; from pathlib import Path; from tools.sim import procs; "
        "from tools.sim.__main__ import stop_on_terminate; stop_on_terminate(); "
        "c = procs.spawn([sys.executable, '-c', 'import time; time.sleep(60)'], "
        f"cwd=Path({str(tmp_path)!r}), log_path=Path({str(tmp_path / 'child.log')!r})); "
        "print(c.pid, flush=True); time.sleep(60)"
    )
    harness = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    child = int(harness.stdout.readline())
    assert _alive(child)
    harness.send_signal(getattr(signal, sig))
    assert harness.wait(10) == 128 + getattr(signal, sig)
    deadline = time.monotonic() + 5
    while _alive(child) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _alive(child)


def _alive(pid: int) -> bool:
    """Running (a zombie waiting for init to reap it counts as gone)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_stream_stats():
    s = stream_stats([0.0, 0.1, 0.2, 1.0, 1.1], [40, 50, 60, 70, 80])
    assert s["count"] == 5 and s["rate_hz"] == pytest.approx(3.64, abs=0.01)
    assert s["max_gap_s"] == pytest.approx(0.8) and s["gaps_over_0_5s"] == 1 and s["age_ms_p50"] == 60
    assert stream_stats([], [])["count"] == 0


def _rec(t: float, x: float, y: float) -> TargetRecord:
    return TargetRecord(t, int(t * 1e6) - 50_000, 1, 0.0, 0.0, 5.0, x, y, -0.1, 1)


def test_landing_metrics_and_aggregate():
    scene = bright_pad_scene(0, size_m=30.0, pad_centre_ne=(6.0, 4.0), pad_side_m=6.0)
    targets = [_rec(10.0 + 0.1 * i, 6.0, 4.0) for i in range(50)] + [
        _rec(16.0 + 0.1 * i, 6.2, 4.0) for i in range(20)
    ]
    texts = [
        SimpleNamespace(t=12.0, text="PrecLand: Target Lost"),
        SimpleNamespace(t=30.0, text="PrecLand: Target Lost"),
    ]
    m = landing_metrics(
        scene=scene,
        touchdown=(6.1, 4.0),
        t_land=10.0,
        t_down=18.0,
        targets=targets,
        texts=texts,
        ground_of=lambda r: (r.x, r.y),
        height_at=lambda t: 3.0,
    )
    assert m["touchdown_safe"] and m["clearance_m"] == pytest.approx(2.9, abs=0.1)
    assert m["chosen_point_ne"] == [6.2, 4.0] and m["horizontal_error_m"] == pytest.approx(0.1)
    assert m["target_lost_count"] == 1 and m["target_lost_count_flight"] == 2
    assert m["gaps_descent"] == [{"t_s": 4.9, "gap_s": 1.1, "height_m": 3.0}]
    control = dict(m, payload=False, autopilot="ardupilot", touchdown_safe=False, clearance_m=0.0)
    agg = aggregate(
        [
            dict(m, payload=True, autopilot="ardupilot"),
            control,
            {"autopilot": "ardupilot", "payload": False, "error": "x"},
        ]
    )
    assert agg["ardupilot/payload"]["safe_rate"] == 1.0
    assert (
        agg["ardupilot/control"] == pytest.approx(agg["ardupilot/control"])
        and agg["ardupilot/control"]["errors"] == 1
        and agg["ardupilot/control"]["safe_rate"] == 0.0
    )


@pytest.mark.parametrize(
    "args,needle",
    [
        (
            ["fly", "--sitl", "/nonexistent/arducopter"],
            "ArduCopter SITL binary /nonexistent/arducopter not found",
        ),
        (
            ["fly", "--autopilot", "px4", "--px4", "/nonexistent"],
            "PX4 SITL binary /nonexistent/bin/px4 not found",
        ),
        (
            ["fly", "--model", "/nonexistent.tflite", "--sitl", sys.executable],
            "model /nonexistent.tflite not found",
        ),
        (["fly", "--scene", "bogus", "--sitl", sys.executable], "--scene 'bogus'"),
        (["fly", "--autopilot", "px4", "--gimbal"], "--gimbal: only ArduPilot"),
        (["fly", "--gimbal", "20", "--sitl", sys.executable], "--gimbal 20: the pitch must lie in [-90, 0]"),
    ],
)
def test_cli_errors_are_one_line(args, needle):
    res = subprocess.run(
        [sys.executable, "-m", "tools.sim", *args], capture_output=True, text=True, timeout=60
    )
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("python -m tools.sim fly: error: ") and needle in lines[0]


class _ParamPeer(threading.Thread):
    """An autopilot's parameter protocol on UDP, decoded by pymavlink: it ignores the first
    `lose` PARAM_SETs of each name (a lossy link) and takes every value except those in `refuse`."""

    def __init__(self, port: int, *, lose: int = 1, refuse: tuple[str, ...] = ()) -> None:
        super().__init__(daemon=True)
        self.conn = mavutil_v2().mavlink_connection(
            f"udpin:127.0.0.1:{port}", source_system=1, source_component=1
        )
        self.lose, self.refuse = lose, refuse
        self.values: dict[str, float] = {"PLD_FAPPR_ALT": 0.1, "PLD_HACC_RAD": 0.2}
        self.sets: dict[str, int] = {}
        self.stop = threading.Event()

    def run(self) -> None:
        while not self.stop.is_set():
            msg = self.conn.recv_match(type="PARAM_SET", blocking=True, timeout=0.1)
            if msg is None:
                continue
            name = msg.param_id.rstrip("\x00")
            self.sets[name] = self.sets.get(name, 0) + 1
            if self.sets[name] <= self.lose:
                continue
            if name not in self.refuse:
                self.values[name] = msg.param_value
            self.conn.mav.param_value_send(name.encode(), self.values[name], 9, len(self.values), 0)


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("refuse", [(), ("PLD_HACC_RAD",)])
def test_set_params_resends_until_read_back_and_names_what_was_not_taken(refuse):
    port = _free_udp_port()
    peer = _ParamPeer(port, refuse=refuse)
    peer.start()
    link = VehicleLink(f"udpout:127.0.0.1:{port}", "px4")
    try:
        wanted = {"PLD_FAPPR_ALT": 4.0, "PLD_HACC_RAD": 0.5}
        if not refuse:
            assert link.set_params(wanted, timeout_s=8.0) == pytest.approx(wanted)
            assert peer.values == pytest.approx(wanted)
            assert all(n >= 2 for n in peer.sets.values())  # the lost first set was sent again
        else:
            with pytest.raises(FlightError, match=r"PLD_HACC_RAD=0\.5 \(read back 0\.2") as err:
                link.set_params(wanted, timeout_s=3.0)
            assert "PLD_FAPPR_ALT" not in str(err.value)
    finally:
        link.close()
        peer.stop.set()
        peer.join(1.0)
        peer.conn.close()
