"""The live loop's wall-clock figures against a simulated autopilot on 127.0.0.1 (moved out of the tests).

    python -m benchmarks.loopback [--seconds S] [--repeats N]
    payload bench loopback ...

Per repeat: the service with the test suite's brightness backend and an in-memory 20 fps camera
sends LANDING_TARGET to a pymavlink autopilot for S seconds; then `payload run` (real numpy backend on
the test fixture model, no camera, no autopilot) is timed for idle CPU and for SIGTERM -> exit. Prints
medians over the repeats of: target rate, age on arrival (arrival - time_usec; median and p95), the
largest heartbeat gap, the time from a scene turning unsafe to the last target, idle CPU and stop time.
These were test assertions (12-21 Hz, < 270 ms, < 350 ms, < 2 s, idle < 5 %); on a loaded machine they
are measurements, not pass/fail. Needs a source checkout (it uses tests/service's fakes).
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FIXTURE = ROOT / "tests" / "fixtures" / "models" / "unet_3stage.tflite"


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def one_loop(seconds: float) -> dict[str, float]:
    """Rate, arrival age, heartbeat gap and unsafe->silent time of one service run."""
    from tests.fakes.autopilot import SimAutopilot
    from tests.fakes.service import SwitchableSource, free_udp_port
    from tests.service.svc_harness import make_config, running

    with SimAutopilot(free_udp_port()) as fc:
        cam = SwitchableSource(fps=20)
        with running(make_config(fc.port), source=cam):
            first = fc.wait_for("LANDING_TARGET", count=5, timeout=30)
            t0 = first[-1].t
            time.sleep(seconds)
            lts = fc.of_type("LANDING_TARGET", since=t0)
            cam.set_safe(False)
            t_switch = time.monotonic()
            time.sleep(1.5)
            after = fc.of_type("LANDING_TARGET", since=t_switch)
        hb = [r.t for r in fc.of_type("HEARTBEAT")]
    ages = [(r.t * 1e6 - r.msg.time_usec) / 1e3 for r in lts]
    return {
        "rate_hz": (len(lts) - 1) / (lts[-1].t - lts[0].t),
        "age_ms_median": statistics.median(ages),
        "age_ms_p95": float(np.percentile(ages, 95)),
        "heartbeat_gap_max_s": float(np.max(np.diff(hb))) if len(hb) > 1 else float("nan"),
        "unsafe_to_silent_ms": (max((r.t for r in after), default=t_switch) - t_switch) * 1e3,
    }


def one_process() -> dict[str, float]:
    """Idle CPU of `payload run` with no camera and no autopilot, and its SIGTERM -> exit time."""
    with tempfile.TemporaryDirectory() as tmp:
        status = Path(tmp) / "status.json"
        proc = subprocess.Popen(
            [sys.executable, "-m", "payload", "run", "--source", "/dev/video99", "--mavlink",
             "/dev/ttyNOPE0:921600", "--model", str(FIXTURE), "--backend", "numpy", "--status-file",
             str(status), "--set", "service.status_period_s=0.5"],
            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        try:
            deadline = time.monotonic() + 60
            while not status.exists() and time.monotonic() < deadline:
                time.sleep(0.05)
            cpu0, w0 = _cpu_s(proc.pid), time.monotonic()
            time.sleep(3.0)
            idle = (_cpu_s(proc.pid) - cpu0) / (time.monotonic() - w0)
            t0 = time.monotonic()
            proc.send_signal(signal.SIGTERM)
            proc.wait(timeout=30)
            stop_s = time.monotonic() - t0
        finally:
            if proc.poll() is None:
                proc.kill()
    return {"idle_cpu_percent": idle * 100, "sigterm_to_exit_s": stop_s}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="payload bench loopback", description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3.0, help="sending time per repeat (default 3)")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))  # the test fakes: tests.fakes.*
    rows = [{**one_loop(args.seconds), **one_process()} for _ in range(args.repeats)]
    print(
        f"service loopback, 20 fps camera, fake backend; {args.repeats} repeats of {args.seconds:g} s "
        f"(medians); {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}"
    )
    for key in rows[0]:
        values = [r[key] for r in rows]
        print(
            f"  {key:<22} {statistics.median(values):10.2f}   (min {min(values):.2f}, max {max(values):.2f})"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
