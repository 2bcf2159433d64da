"""End to end on the real ArduCopter SITL with MAVSDK flying the mission (`--mission mavsdk`): MAVSDK, a
second MAVLink implementation on SERIAL2, waits for the GPS, arms, takes off, flies to the start point
and switches to LAND; the harness's pymavlink link on SERIAL0 keeps the pose for the camera simulator
and detects the touchdown; payload (the known bright-is-safe model) guides AC_PrecLand onto the pad.
Skips when the SITL binary or the mavsdk package is absent.
"""

from __future__ import annotations

import importlib.util

import pytest
from known_model import PAD_START_NE, centred_pad_scene, fly_known_model, process_gone

from tools.sim.autopilot import missing_reason

pytestmark = pytest.mark.slow

REASON = missing_reason("ardupilot") or (
    None if importlib.util.find_spec("mavsdk") else "the mavsdk package (extra 'mavsdk') is not installed"
)


@pytest.mark.shared("sitl/arducopter")  # the prebuilt SITL of this workplace
@pytest.mark.skipif(REASON is not None, reason=REASON or "")
def test_mavsdk_flies_the_mission_and_ardupilot_lands_on_the_only_safe_area(tmp_path):
    scene, start = centred_pad_scene(), PAD_START_NE
    assert scene.lookup(*start) == (False, 0.0)  # the start point is unsafe ground
    rec = fly_known_model(tmp_path, "ardupilot", scene, start, mission="mavsdk")
    assert "error" not in rec, rec.get("error")
    assert rec["mission"] == "mavsdk" and "mavsdk_discovery_s" in rec
    assert rec["touchdown_safe"], rec["touchdown_ne"]
    assert rec["clearance_m"] > 0.5
    assert rec["chosen_point_safe"] and rec["horizontal_error_m"] < 1.0
    assert rec["target_lost_count"] == 0, rec["gaps_descent"]
    assert "PrecLand: Init Complete" in rec["precland_texts"]
    assert rec["targets_descent"]["count"] > 50
    assert rec["payload_exit"] == 0
    assert all(process_gone(pid) for pid in rec["pids"])  # SITL and payload stopped
