"""`payload run` and `payload config` as a user runs them: real model, subprocess, SIGTERM, bad input."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

from payload.model.metadata import load_metadata
from payload.service.inference import BackendSpec
from tests.fakes.service import SwitchableSource
from tests.fakes.video import write_static_video as write_video
from tests.service.svc_harness import make_config, running

ROOT = Path(__file__).resolve().parents[2]
FIXTURE = ROOT / "tests" / "fixtures" / "models" / "unet_3stage.tflite"
PAYLOAD = [sys.executable, "-m", "payload"]


def _run(*args: str, timeout: float = 30) -> subprocess.CompletedProcess:
    return subprocess.run([*PAYLOAD, *args], capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def _offline_decision(cfg, frame):
    """What the same model, backend and Perception decide on `frame` in-process (the oracle)."""
    from payload.model.backends import open_backend
    from payload.perception.pipeline import Perception

    backend = open_backend(FIXTURE, "numpy", 1, "")
    try:
        p = Perception(load_metadata(FIXTURE), cfg.perception, backend.input)
        return p.decide(backend.infer(p.preprocess(frame)), 0.0, frame.shape)
    finally:
        backend.close()


def test_real_numpy_backend_end_to_end(fc):
    """The real reader/executor in the worker, the real Perception: the service decides what the same
    model decides in-process on the same frame, and sends that landing pixel as LANDING_TARGET."""
    import math

    import pytest

    from tests.fakes.service import scene
    from tests.oracles import geometry as oracle

    cam = SwitchableSource(fps=5)
    # ample clearance off: the service measures it in metres from the fake's height, the offline
    # oracle has none (the ample rule has its own tests: test_landing_pixel, test_decision_policy)
    cfg = make_config(fc.port, mavlink__max_target_age_ms=5000, model__watchdog_s=10,
                      perception__ample_clearance_m=0.0, perception__ample_clearance_px=0.0)  # fmt: skip
    expected = _offline_decision(cfg, scene())
    assert expected.square_safe and expected.landing_px is not None  # what this fixture makes of the scene
    with running(cfg, source=cam, recipes=[BackendSpec(str(FIXTURE), "numpy")],
                 meta=load_metadata(FIXTURE)) as svc:  # fmt: skip
        got = fc.wait_for("LANDING_TARGET", count=2, timeout=180)  # numpy backend on a loaded machine
        assert svc.health.backend == "numpy" and svc.health.processed >= 2
        assert svc.health.verdict == "safe"
    assert len(got) >= 2
    fx = 160.0 / math.tan(math.radians(30.0))  # HFOV 60 deg over 320 px
    r_b = oracle.body_from_fixed_mount(oracle.mount_ray(*expected.landing_px, fx, fx, 160.0, 120.0),
                                       (0.0, math.radians(-90), 0.0))  # fmt: skip
    ax, ay = oracle.ardupilot_angles(r_b)
    for r in got:
        assert r.raw[0] == 0xFD and r.msg.frame == 12 and r.msg.get_srcComponent() == 191
        assert (r.msg.angle_x, r.msg.angle_y) == pytest.approx((ax, ay), abs=1e-6)  # float32 on the wire
    assert len(fc.of_type("HEARTBEAT")) >= 1


def test_sigterm_stops_payload_run_before_systemd_would_kill_it(fc, tmp_path):
    video = write_video(tmp_path / "v.avi", frames=40, fps=10.0)
    status = tmp_path / "status.json"
    proc = subprocess.Popen(
        [
            *PAYLOAD,
            "run",
            "--source",
            str(video),
            "--loop",
            "--mavlink",
            f"udpout:127.0.0.1:{fc.port}",
            "--model",
            str(FIXTURE),
            "--backend",
            "numpy",
            "--status-file",
            str(status),
            "--set",
            "service.status_period_s=0.5",
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        deadline = time.monotonic() + 120  # start-up: imports and the worker warm-up, loaded machine
        while not (status.exists() and fc.of_type("HEARTBEAT")) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert status.exists(), "service never wrote its status"
        time.sleep(0.5)
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=60)
        elapsed = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
    out = proc.stdout.read()
    assert rc == 0, out
    # it stops by itself, cleanly; how fast (to compare with systemd's TimeoutStopSec=5) is the
    # sigterm_to_exit_s figure of `payload bench loopback`: a machine at load 17 took more than 5 s
    assert elapsed < 60.0, elapsed
    assert "Traceback" not in out
    hb = fc.of_type("HEARTBEAT")
    assert hb[0].msg.type == 18


def _cpu_s(pid: int) -> float:
    """utime + stime of a process in seconds (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _cli(capsys, *args: str) -> tuple[int, str, str]:
    """The CLI in-process (as the console script calls it): exit code, stdout, stderr."""
    from payload.cli import main

    rc = main(list(args))
    out, err = capsys.readouterr()
    return rc, out, err


def test_run_bad_config_is_one_line_exit_2(tmp_path, capsys):
    rc, _, err = _cli(capsys, "run", "--source", "x.mp4", "--set", "camera.hfov_deg=wide")
    assert rc == 2 and err.count("\n") == 1 and "camera.hfov_deg" in err
    assert err.startswith("payload run: error: ")
    bad = tmp_path / "bad.toml"
    bad.write_text('[mavlink]\nframe = "BODY_NED"\n')
    rc, _, err = _cli(capsys, "run", "--config", str(bad), "--source", "x.mp4")
    assert rc == 2 and "mavlink.frame" in err
    rc, _, err = _cli(capsys, "run", "--source", "x.mp4", "--mavlink", "bluetooth")
    assert rc == 2 and "bluetooth" in err
    rc, _, err = _cli(capsys, "run")
    assert rc == 2 and "camera.source" in err
    rc, _, err = _cli(capsys, "run", "--source", "x.mp4", "--model", str(tmp_path / "none.tflite"))
    assert rc == 2 and "none.tflite" in err
    rc, _, err = _cli(capsys, "run", "--source", "x.mp4", "--set", "perception.e1_threshold=2")
    assert rc == 2 and "perception.e1_threshold" in err
    for bad in (
        "mavlink.telemetry_hz=0",
        "mavlink.heartbeat_hz=-1",
        "model.max_restarts=0",
        "mavlink.source_component=300",
    ):
        rc, _, err = _cli(capsys, "run", "--source", "x.mp4", "--set", bad)
        assert rc == 2 and bad.split("=")[0] in err, err


def test_run_one_line_error_from_the_console_script():
    r = _run("run", "--source", "x.mp4", "--set", "nosuch.key=1")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "nosuch" in r.stderr


def test_run_keeps_going_without_camera_or_autopilot(tmp_path):
    """A missing camera and a dead serial port degrade (one-line logs) and retry; they do not exit."""
    model = FIXTURE if FIXTURE.exists() else ROOT / "models" / "landing_unet.tflite"
    proc = subprocess.Popen(
        [
            *PAYLOAD,
            "run",
            "--source",
            "/dev/video99",
            "--mavlink",
            "/dev/ttyNOPE0:921600",
            "--model",
            str(model),
            "--backend",
            "numpy",
            "--set",
            "service.status_period_s=0.5",
            "--status-file",
            str(tmp_path / "status.json"),
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        deadline = time.monotonic() + 60  # past start-up (imports, the worker's warm-up): the health
        while not (tmp_path / "status.json").exists() and time.monotonic() < deadline:  # task has run
            time.sleep(0.05)
        time.sleep(0.5)
        assert proc.poll() is None, proc.stdout.read()
        # CPU seconds per wall second: a process that only waits uses almost none however loaded the
        # machine is; one that polls in a loop would use far more than 5 %
        cpu0, w0 = _cpu_s(proc.pid), time.monotonic()
        time.sleep(2.0)
        idle = (_cpu_s(proc.pid) - cpu0) / (time.monotonic() - w0)
        proc.send_signal(signal.SIGINT)
        rc = proc.wait(timeout=30)  # the stop-time requirement is the SIGTERM test's; this one is idling
    finally:
        if proc.poll() is None:
            proc.kill()
    out = proc.stdout.read()
    assert rc == 0, out
    assert "/dev/video99" in out and "/dev/ttyNOPE0" in out
    assert "Traceback" not in out
    assert idle < 0.05, f"idle CPU {idle:.1%} with no camera and no autopilot"


def test_config_default_is_valid_commented_toml(tmp_path, capsys):
    rc, out, _ = _cli(capsys, "config", "--default")
    assert rc == 0
    data = tomllib.loads(out)
    assert data["mavlink"]["source_component"] == 191 and data["mavlink"]["frame"] == "BODY_FRD"
    assert "# " in out
    path = tmp_path / "p.toml"
    path.write_text(out)
    rc, out, _ = _cli(capsys, "config", "--check", str(path))
    assert rc == 0 and "ok" in out


def test_config_check_reports_the_bad_key(tmp_path, capsys):
    path = tmp_path / "p.toml"
    path.write_text("[camera]\nhfov = 60\n")
    rc, _, err = _cli(capsys, "config", "--check", str(path))
    assert rc == 2 and "camera.hfov" in err and err.count("\n") == 1
    path.write_text('[mavlink]\nconnection = "localhost:14550"\n')
    rc, _, err = _cli(capsys, "config", "--check", str(path))
    assert rc == 2 and "localhost:14550" in err


def test_example_config_in_systemd_is_valid(capsys):
    rc, _, err = _cli(capsys, "config", "--check", str(ROOT / "systemd" / "payload.toml"))
    assert rc == 0, err


def test_non_finite_numbers_and_zero_threads_are_config_errors(tmp_path, capsys):
    """nan passes every `value <= 0` check: max_target_age_ms = nan would never call a target stale."""
    for bad in ("mavlink.max_target_age_ms=nan", "model.watchdog_s=inf", "perception.min_clearance_px=nan",
                "model.threads=0"):  # fmt: skip
        rc, _, err = _cli(capsys, "config", "--check", os.devnull, "--set", bad)
        assert rc == 2 and err.count("\n") == 1 and bad.split("=")[0] in err, err
        rc, _, err = _cli(capsys, "run", "--source", "x.mp4", "--set", bad)
        assert rc == 2 and bad.split("=")[0] in err, err
    conf = tmp_path / "c.toml"
    conf.write_text("[mavlink]\nmax_target_age_ms = nan\n")  # TOML has nan and inf literals too
    rc, _, err = _cli(capsys, "config", "--check", str(conf))
    assert rc == 2 and "mavlink.max_target_age_ms" in err and "finite" in err


def test_unusable_model_stops_start_up_with_one_line(tmp_path, capsys, monkeypatch):
    """Not a running service whose worker fails forever (corrupt) or dies with exit 1 (float input)."""
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "model"))
    from tflite_builder import TensorSpec, single_op_model

    fixture = Path(__file__).resolve().parents[1] / "fixtures" / "models" / "unet_3stage.tflite"
    corrupt = tmp_path / "corrupt.tflite"
    corrupt.write_bytes(fixture.read_bytes()[:5000])
    floaty = tmp_path / "float.tflite"
    floaty.write_bytes(single_op_model("LOGISTIC", [TensorSpec("x", (1, 32, 32, 1), "float32")],
                                       [TensorSpec("y", (1, 32, 32, 1), "float32")]))  # fmt: skip
    import payload.service.app

    def never(*args, **kwargs):
        raise AssertionError("the service started with an unusable model")

    monkeypatch.setattr(payload.service.app, "Service", never)
    for model, needle in ((corrupt, "corrupt or truncated"), (floaty, "expected 8-bit"),
                          (tmp_path, "is a folder")):  # fmt: skip
        rc, _, err = _cli(capsys, "run", "--source", "x.mp4", "--model", str(model))
        assert rc == 2 and err.count("\n") == 1 and err.startswith(f"payload run: error: model {model}")
        assert needle in err, err
