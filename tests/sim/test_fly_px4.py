"""End to end on the real PX4 SIH: the same known-model scenario as the ArduPilot test, flown with
AUTO.PRECLAND and payload's `px4_mode = local_ned`. Skips when the PX4 binary is absent."""

from __future__ import annotations

import pytest
from known_model import fly_known_model

from tools.sim.autopilot import missing_reason
from tools.sim.harness import PX4_PARAMS
from tools.sim.scene import bright_pad_scene

pytestmark = pytest.mark.slow

REASON = missing_reason("px4")


@pytest.mark.shared("px4/bin")  # the prebuilt SITL of this workplace
@pytest.mark.skipif(REASON is not None, reason=REASON or "")
def test_px4_precland_lands_on_the_only_safe_area(tmp_path):
    scene = bright_pad_scene(0, pad_centre_ne=(6.0, 4.0), pad_side_m=6.0)
    rec = fly_known_model(tmp_path, "px4", scene, (0.0, 0.0))
    assert "error" not in rec, rec.get("error")
    assert rec["autopilot_params"] == pytest.approx(PX4_PARAMS)  # read back: PX4 took them
    assert rec["touchdown_safe"], rec["touchdown_ne"]
    assert rec["chosen_point_safe"] and rec["horizontal_error_m"] < 1.5
    stream = rec["targets_descent"]
    assert stream["count"] > 50  # rates, gaps and ages are measured (bench), not asserted: machine load
    assert rec["payload_exit"] == 0
