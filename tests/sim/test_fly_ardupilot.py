"""End to end on the real ArduCopter SITL: camera simulator -> `payload run` (a model whose output is
known: bright = safe) -> LANDING_TARGET -> AC_PrecLand -> touchdown on the only safe area, a bright pad.

The vehicle stands on the pad (home) while payload streams, climbs over it (no 'Target Lost' while the
site stays safe: the ground-noise distance of issue 10), flies to the start point 5.4 m away over unsafe
ground, hovers and lands in LAND. Skips when the SITL binary is absent (a clone without ../shared).
"""

from __future__ import annotations

import pytest
from known_model import PAD_START_NE, centred_pad_scene, fly_known_model, process_gone

from tools.sim.autopilot import missing_reason
from tools.sim.harness import ARDUPILOT_PARAMS

pytestmark = pytest.mark.slow

REASON = missing_reason("ardupilot")


@pytest.mark.shared("sitl/arducopter")  # the prebuilt SITL of this workplace
@pytest.mark.skipif(REASON is not None, reason=REASON or "")
def test_ardupilot_lands_on_the_only_safe_area(tmp_path):
    scene, start = centred_pad_scene(), PAD_START_NE
    assert scene.lookup(*start) == (False, 0.0)  # the start point is unsafe ground
    rec = fly_known_model(tmp_path, "ardupilot", scene, start)
    assert "error" not in rec, rec.get("error")
    assert rec["touchdown_safe"], rec["touchdown_ne"]
    assert rec["clearance_m"] > 0.5
    assert rec["chosen_point_safe"] and rec["horizontal_error_m"] < 1.0
    texts = rec["autopilot_texts"]
    descent = [t for t in texts if t[0] >= rec["phases_s"]["land"]]
    assert rec["target_lost_count"] == 0, (descent, rec["gaps_descent"])
    climb = [text for t, text in texts if t <= rec["phases_s"]["airborne"]]
    assert "PrecLand: Target Found" in climb and "PrecLand: Init Complete" in climb, texts
    assert "PrecLand: Target Lost" not in climb, texts
    assert "PrecLand: Init Complete" in rec["precland_texts"]
    stream = rec["targets_descent"]
    assert stream["count"] > 50  # rates, gaps and ages are measured (bench), not asserted: machine load
    assert rec["payload_exit"] == 0
    assert rec["autopilot_params"] == pytest.approx(ARDUPILOT_PARAMS)  # read back: ArduPilot took them
    assert all(process_gone(pid) for pid in rec["pids"])  # SITL and payload stopped
