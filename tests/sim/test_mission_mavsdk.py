"""The MAVSDK mission's parts: where it connects, the local -> global target, the home-settled rule, and
what MAVSDK really puts on the wire for PX4's AUTO.PRECLAND (decoded by pymavlink from a fake autopilot).
"""

from __future__ import annotations

import math
import socket
import sys
import threading
import time

import pytest
from hypothesis import given
from hypothesis import strategies as st

from payload.mavlink.link import mavutil_v2
from tools.sim.mission_mavsdk import MavsdkMission, connection_url, global_target
from tools.sim.vehicle import FlightError, settled


def _haversine_m(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    p1, p2 = math.radians(lat1), math.radians(lat2)
    dp, dl = p2 - p1, math.radians(lon2 - lon1)
    a = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2 * 6378137.0 * math.asin(math.sqrt(a))


def test_each_autopilot_gets_a_link_of_its_own_beside_the_harness():
    assert connection_url("ardupilot", 0) == "tcpout://127.0.0.1:5763"  # SERIAL2 (harness: SERIAL0)
    assert connection_url("ardupilot", 3) == "tcpout://127.0.0.1:5793"
    assert connection_url("px4", 2) == "udpout://127.0.0.1:14282"  # onboard payload link (harness: 18572)


def test_the_vehicles_own_point_maps_to_its_own_fix():
    fix = (-35.363262, 149.165237, 596.5)
    assert global_target(fix, (3.0, -2.0, 12.0), (3.0, -2.0, 12.0)) == fix


@given(
    lat=st.floats(-70, 70),
    dn=st.floats(-60, 60),
    de=st.floats(-60, 60),
    dh=st.floats(-10, 10),
)
def test_the_target_is_the_local_offset_away_on_the_sphere(lat, dn, de, dh):
    here = (lat, 149.0, 584.0)
    lat2, lon2, amsl = global_target(here, (1.0, 2.0, 10.0), (1.0 + dn, 2.0 + de, 10.0 + dh))
    assert _haversine_m(lat, 149.0, lat2, lon2) == pytest.approx(math.hypot(dn, de), abs=0.01)
    if abs(dn) > 1e-3:
        assert (lat2 > lat) == (dn > 0)  # north is north
    if abs(de) > 1e-3:
        assert (lon2 > 149.0) == (de > 0)  # east is east
    assert amsl == pytest.approx(584.0 + dh)


def test_a_home_altitude_is_settled_only_when_held_for_the_whole_window():
    assert not settled([], 10.0, 4.0, 0.2)
    assert not settled([(8.0, 584.0)], 10.0, 4.0, 0.2)  # not seen for 4 s yet
    assert settled([(5.0, 584.0)], 10.0, 4.0, 0.2)  # re-sent only on change: held since 5 s
    assert settled([(1.0, 580.0), (5.0, 584.0), (9.0, 584.1)], 10.0, 4.0, 0.2)
    assert not settled([(1.0, 580.0), (5.0, 584.0), (9.0, 584.5)], 10.0, 4.0, 0.2)
    assert not settled([(1.0, 580.0), (7.0, 584.0)], 10.0, 4.0, 0.2)  # the value at 6 s was 580


class _FakePx4:
    """A UDP 'autopilot' (system 3, PX4, quadrotor) that heartbeats to whoever talks to it, ACKs every
    COMMAND_LONG with `result` and keeps what it received (pymavlink's decoding, not MAVSDK's)."""

    def __init__(self, result: int = 0):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.port = self.sock.getsockname()[1]
        self.mav = mavutil_v2().mavlink.MAVLink(None, srcSystem=3, srcComponent=1)
        self.result = result
        self.commands: list = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        peer, last_hb = None, 0.0
        while not self._stop.is_set():
            if peer and time.monotonic() - last_hb > 0.3:
                self.sock.sendto(self.mav.heartbeat_encode(2, 12, 1, 0, 3).pack(self.mav), peer)
                last_hb = time.monotonic()
            try:
                data, peer = self.sock.recvfrom(4096)
            except TimeoutError:
                continue
            for msg in self.mav.parse_buffer(data) or []:
                if msg.get_type() == "COMMAND_LONG" and msg.target_system == 3:
                    self.commands.append(msg)
                    ack = self.mav.command_ack_encode(msg.command, self.result, 0, 0, 245, 190)
                    self.sock.sendto(ack.pack(self.mav), peer)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.sock.close()


@pytest.fixture
def fake_px4(request):
    pytest.importorskip("mavsdk", reason="the mavsdk extra is not installed")
    fake = _FakePx4(getattr(request, "param", 0))
    yield fake
    fake.close()


def test_precland_goes_out_as_do_set_mode_auto_precland(fake_px4):
    mission = MavsdkMission(f"udpout://127.0.0.1:{fake_px4.port}", "px4", discover_s=10)
    try:
        assert mission.sysid == 3
        mission.land(precision=True)
    finally:
        mission.close()
    modes = [c for c in fake_px4.commands if c.command == 176]
    assert len(modes) == 1
    m = modes[0]
    assert (m.target_component, m.param1, m.param2, m.param3) == (1, 1.0, 4.0, 9.0)


@pytest.mark.parametrize("fake_px4", [4], indirect=True)  # MAV_RESULT_FAILED
def test_a_refused_precland_is_a_flight_error(fake_px4):
    mission = MavsdkMission(f"udpout://127.0.0.1:{fake_px4.port}", "px4", discover_s=10)
    try:
        with pytest.raises(FlightError, match="PRECLAND refused"):
            mission.land(precision=True)
    finally:
        mission.close()


def test_no_autopilot_is_a_flight_error_not_a_hang():
    pytest.importorskip("mavsdk", reason="the mavsdk extra is not installed")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as quiet:
        quiet.bind(("127.0.0.1", 0))
        with pytest.raises(FlightError, match="found no autopilot"):
            MavsdkMission(f"udpout://127.0.0.1:{quiet.getsockname()[1]}", "px4", discover_s=1)


def test_mission_mavsdk_without_the_package_is_one_line(monkeypatch, capsys):
    import importlib.util

    from tools.sim.__main__ import main

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "mavsdk" else real(name, *a)
    )
    assert main(["fly", "--mission", "mavsdk", "--sitl", sys.executable]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    fly_error = "python -m tools.sim fly: error: "
    assert lines == [fly_error + "--mission mavsdk needs the mavsdk package (pip install 'payload[mavsdk]')"]
