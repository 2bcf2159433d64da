"""A model whose output is known: one LOGISTIC op, P(safe) = sigmoid(0.05 * (gray - 128)).

Bright ground (gray > 160) is safe with P > 0.83, dark ground (gray < 90) unsafe with P < 0.13; built
without TensorFlow (tests/model/tflite_builder.py), with its metadata JSON beside it; and the scenario
the SITL flight tests fly with it (`fly_known_model`).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import TYPE_CHECKING

from tests.model.tflite_builder import TensorSpec, single_op_model

if TYPE_CHECKING:
    from tools.sim.scene import SimScene

SIDE = 128
SLOPE = 0.05  # per gray level


def write_bright_is_safe_model(folder: Path, side: int = SIDE) -> Path:
    """bright_safe.tflite (+ .json) in `folder`; uint8 in (scale SLOPE, zero point 128), uint8 out (1/256)."""
    model = single_op_model(
        "LOGISTIC",
        [TensorSpec("gray", (1, side, side, 1), "uint8", SLOPE, 128)],
        [TensorSpec("p_safe", (1, side, side, 1), "uint8", 1 / 256, 0)],
    )
    path = folder / "bright_safe.tflite"
    path.write_bytes(model)
    meta = {
        "name": "bright_safe",
        "input_height": side,
        "input_width": side,
        "channels": 1,
        # real input = pixel * scale + offset = SLOPE * (pixel - 128): the tensor then holds the pixel itself
        "input_scale": SLOPE,
        "input_offset": -128 * SLOPE,
        "classes": ["safe"],
        "safe_class": "safe",
        "theta_safe": 0.6,
        "theta_danger": 0.4,
        "e1_kernel": 7,
        "e2_history": 3,
    }
    (folder / "bright_safe.json").write_text(json.dumps(meta))
    return path


PAD_START_NE = (-4.5, -3.0)  # unsafe ground beside the centred pad of `centred_pad_scene`


def centred_pad_scene() -> SimScene:
    """The ArduPilot flight tests' scene: one 6 m bright pad at home in 40 m of dark ground."""
    from tools.sim.scene import bright_pad_scene

    return bright_pad_scene(0, size_m=40.0, res_m=0.02, pad_centre_ne=(0.0, 0.0), pad_side_m=6.0)


def process_gone(pid: int) -> bool:
    """True when no process `pid` exists any more (the flight left nothing behind)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def fly_known_model(
    folder: Path, autopilot: str, scene: SimScene, start_ne: tuple[float, float], mission: str = "pymavlink"
) -> dict:
    """The flight record of the known-model scenario: payload with this model (written into `folder`)
    on `autopilot`, from `start_ne` at 10 m, 3 s hover, then land (90 s at the most); the mission
    flown by `mission` (pymavlink or mavsdk)."""
    from tools.sim.harness import Scenario, fly

    return fly(
        Scenario(
            scene=scene,
            autopilot=autopilot,
            start_ne=start_ne,
            alt_m=10.0,
            hover_s=3.0,
            model=write_bright_is_safe_model(folder),
            backend="litert",
            land_timeout_s=90.0,
            mission=mission,
        )
    )


def main() -> None:
    """Regenerate the committed copy: `python -m tests.sim.known_model` (for `tools.sim --scene pad`)."""
    print(write_bright_is_safe_model(FIXTURE.parent))


FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "models" / "bright_safe.tflite"

if __name__ == "__main__":
    main()
