"""Closed-loop landings over seeds on the real SITL autopilots (see docs/sim.md):

    python -m benchmarks.sim [--seeds 20] [--autopilot ardupilot --autopilot px4] [--scene procedural]
                             [--model M] [--mission pymavlink|mavsdk] [--gimbal] [--out out/sim]

Each seed is flown with payload and as the control run (vertical landing); prints the aggregate
(touchdown on safe ground, clearance, error to the chosen point, time to land, target gaps) and writes
out/sim/bench.json plus one top-down PNG per landing. Slow: about 1.5-2 minutes per landing, real time.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tools.sim.__main__ import main as sim_main


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m benchmarks.sim",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--autopilot", action="append", choices=("ardupilot", "px4"))
    p.add_argument("--scene", default="procedural")
    p.add_argument("--model", type=Path)
    p.add_argument("--mission", choices=("pymavlink", "mavsdk"), default="pymavlink")
    p.add_argument("--gimbal", action="store_true", help="camera on the stabilised gimbal (ArduPilot)")
    p.add_argument("--out", type=Path, default=Path("out/sim"))
    a = p.parse_args(argv)
    args = [
        "bench",
        "--seeds",
        str(a.seeds),
        "--first-seed",
        str(a.first_seed),
        "--scene",
        a.scene,
        "--report",
        str(a.out / "bench.json"),
    ]
    for ap in a.autopilot or ["ardupilot", "px4"]:
        args += ["--autopilot", ap]
    if a.model:
        args += ["--model", str(a.model)]
    args += ["--mission", a.mission] + (["--gimbal"] if a.gimbal else [])
    return sim_main(args)


if __name__ == "__main__":
    sys.exit(main())
