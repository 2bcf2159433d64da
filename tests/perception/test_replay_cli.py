"""`payload replay`: exit codes, report schema, annotated output, realtime drops, bad input."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from payload import cli
from payload.commands import replay
from payload.model.metadata import ModelMetadata

FIXTURE_MODEL = Path(__file__).resolve().parents[1] / "fixtures" / "models" / "unet_3stage.tflite"


@pytest.fixture
def fake_model(monkeypatch, fake_backend):
    """Replace model loading with the brightness 'model' (bright = safe), 64x64 uint8 input."""
    made = []

    def open_model(cfg):
        b = fake_backend(64)
        made.append(b)
        return (
            b,
            ModelMetadata(input_height=64, input_width=64, theta_safe=0.5, theta_danger=0.5),
            Path("fake"),
        )

    monkeypatch.setattr(replay, "open_model", open_model)
    return made


def run(argv, capsys):
    rc = cli.main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


def test_safe_video_is_safe_and_report_has_the_schema(tmp_path, make_video, fake_model, capsys):
    video = make_video("safe.avi", "safe", n=12)
    report = tmp_path / "r.json"
    rc, out, err = run(["replay", str(video), "--report", str(report)], capsys)
    assert rc == 0, err
    assert "safety prediction 1.00 -> SAFE" in out and "a landing pixel in 12 of 12 frames" in out
    data = json.loads(report.read_text())
    s = data["summary"]
    assert s["frames"] == 12 and s["frames_dropped"] == 0 and s["verdict"] == "safe"
    assert s["safety_prediction"] == 1.0 and s["mode"] == "deterministic"
    assert s["landing_frames"] == 12 and s["last_landing_px"] == data["frames"][-1]["landing_px"]
    for stage in ("decode", "preprocess", "infer", "postprocess", "e1", "e2", "verdict", "landing"):
        assert set(s["latency_ms"][stage]) == {"p50", "p95", "p99", "mean"}
    frames = data["frames"]
    assert [f["index"] for f in frames] == list(range(12))  # every frame, in order
    f = frames[0]
    assert set(f) == {
        "index",
        "timestamp",
        "safe_fraction",
        "square_safe",
        "verdict",
        "safety_prediction",
        "landing_px",
        "clearance_px",
        "gate",
        "timings_ms",
    }
    assert f["gate"] == "" and s["gate_rejected"] == {}  # textured ground passes the frame gate
    assert f["timestamp"] == 0.0 and frames[1]["timestamp"] == pytest.approx(0.1)
    assert f["verdict"] == "safe" and f["square_safe"] is True and f["safe_fraction"] == 1.0
    u, v = f["landing_px"]
    assert 0 <= u < 160 and 0 <= v < 120 and f["clearance_px"] >= 8.0
    assert err == ""  # quiet when stderr is not a terminal


def test_unsafe_video_with_e1_e2_switches_and_annotated_output(tmp_path, make_video, fake_model, capsys):
    video = make_video("unsafe.avi", "unsafe", n=8)
    out_video = tmp_path / "annotated.avi"
    report = tmp_path / "r.json"
    rc, _, _ = run(
        [
            "replay",
            str(video),
            "--out",
            str(out_video),
            "--report",
            str(report),
            "--no-e1",
            "--no-e2",
            "--square",
            "0.2",
            "--set",
            "perception.min_clearance_px=2",
        ],
        capsys,
    )
    assert rc == 0
    s = json.loads(report.read_text())["summary"]
    assert s["verdict"] == "unsafe" and s["safety_prediction"] == 0.0
    assert s["settings"]["e1"] is False and s["settings"]["e2"] is False and s["settings"]["square"] == 0.2
    assert s["settings"]["min_clearance_px"] == 2.0
    cap = cv2.VideoCapture(str(out_video))
    n = 0
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        n += 1
        assert frame.shape == (120, 160, 3)
    assert n == 8
    assert "annotate" in s["latency_ms"]


def test_thresholds_flags_reach_the_pipeline(tmp_path, make_video, fake_model, capsys):
    video = make_video("v.avi", "safe", n=3)
    report = tmp_path / "r.json"
    # bright pixels are P(safe) = 0.86; demanding 0.95 makes the whole frame unsafe
    rc, _, _ = run(["replay", str(video), "--report", str(report), "--theta-safe", "0.95"], capsys)
    assert rc == 0
    s = json.loads(report.read_text())["summary"]
    assert s["settings"]["theta_safe"] == 0.95 and s["settings"]["theta_danger"] == pytest.approx(0.05)
    assert s["verdict"] == "unsafe"


def test_realtime_drops_frames_when_inference_is_slow(
    tmp_path, make_video, monkeypatch, fake_backend, capsys
):
    def open_model(cfg):
        return fake_backend(64, delay_s=0.12), ModelMetadata(input_height=64, input_width=64), Path("slow")

    monkeypatch.setattr(replay, "open_model", open_model)
    video = make_video("rt.avi", "safe", n=20, fps=40.0)  # 25 ms per frame, inference 120 ms
    report = tmp_path / "r.json"
    rc, out, _ = run(["replay", str(video), "--realtime", "--report", str(report)], capsys)
    assert rc == 0
    data = json.loads(report.read_text())
    s = data["summary"]
    assert s["mode"] == "realtime" and s["frames_read"] == 20
    assert s["frames_dropped"] > 5 and s["frames"] + s["frames_dropped"] == 20
    idx = [f["index"] for f in data["frames"]]
    assert idx == sorted(idx) and idx[-1] == 19  # newest frame wins, the last frame is never lost
    assert "dropped" in out


def test_max_frames(tmp_path, make_video, fake_model, capsys):
    report = tmp_path / "r.json"
    rc, _, _ = run(
        ["replay", str(make_video("v.avi", n=10)), "--max-frames", "4", "--report", str(report)], capsys
    )
    assert rc == 0 and json.loads(report.read_text())["summary"]["frames"] == 4


def test_real_model_end_to_end(tmp_path, make_video, capsys):
    report = tmp_path / "r.json"
    video = make_video("v.avi", "unsafe", n=4)
    rc, _, err = run(
        [
            "replay",
            str(video),
            "--model",
            str(FIXTURE_MODEL),
            "--backend",
            "litert",
            "--threads",
            "1",
            "--report",
            str(report),
        ],
        capsys,
    )
    assert rc == 0, err
    data = json.loads(report.read_text())
    assert data["summary"]["frames"] == 4 and data["summary"]["backend"].startswith("litert")
    assert 0.0 <= data["summary"]["safety_prediction"] <= 1.0


def one_line_error(rc, err, *needles):
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("payload replay: error: "), err
    for n in needles:
        assert n in lines[0]


def test_missing_video(tmp_path, fake_model, capsys):
    rc, _, err = run(["replay", str(tmp_path / "nope.mp4")], capsys)
    one_line_error(rc, err, "nope.mp4", "no such file")


def test_unreadable_and_empty_videos(tmp_path, fake_model, capsys):
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"this is not a video" * 100)
    rc, _, err = run(["replay", str(junk)], capsys)
    one_line_error(rc, err, "junk.mp4")
    empty = tmp_path / "empty.avi"
    writer = cv2.VideoWriter(str(empty), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 64))
    writer.release()
    rc, _, err = run(["replay", str(empty)], capsys)
    one_line_error(rc, err, "empty.avi")


def test_corrupt_model(tmp_path, make_video, capsys):
    bad = tmp_path / "bad.tflite"
    bad.write_bytes(b"\x00garbage" * 64)
    rc, _, err = run(["replay", str(make_video("v.avi")), "--model", str(bad), "--backend", "numpy"], capsys)
    one_line_error(rc, err, "bad.tflite")
    rc, _, err = run(["replay", str(make_video("v.avi")), "--model", str(tmp_path / "none.tflite")], capsys)
    one_line_error(rc, err, "none.tflite")


def test_model_input_not_8bit(tmp_path, make_video, monkeypatch, fake_backend, capsys):
    def open_model(cfg):
        return fake_backend(64, dtype=np.float32), ModelMetadata(), Path("float")

    monkeypatch.setattr(replay, "open_model", open_model)
    rc, _, err = run(["replay", str(make_video("v.avi"))], capsys)
    one_line_error(rc, err, "8-bit")


def test_bad_config_override(make_video, fake_model, capsys):
    rc, _, err = run(["replay", str(make_video("v.avi")), "--set", "perception.nope=1"], capsys)
    one_line_error(rc, err, "perception.nope")


def test_no_arguments_uses_the_bundled_sample_and_model(tmp_path, make_video, monkeypatch, capsys):
    from payload import paths

    sample = make_video("sample.avi", "safe", n=3)
    monkeypatch.setattr(paths, "sample_video", lambda: sample)
    monkeypatch.setattr(paths, "default_model", lambda: FIXTURE_MODEL)
    rc, out, err = run(["replay", "--backend", "litert", "--threads", "1"], capsys)
    assert rc == 0, err
    assert str(sample) in out and str(FIXTURE_MODEL) in out
    monkeypatch.setattr(paths, "sample_video", lambda: tmp_path / "missing.mp4")
    rc, _, err = run(["replay"], capsys)
    one_line_error(rc, err, "bundled sample video", "pass a VIDEO")


def test_config_file_and_flag_precedence(tmp_path, make_video, fake_model, capsys):
    conf = tmp_path / "p.toml"
    conf.write_text("[perception]\ntheta_safe = 0.3\ne2_history = 2\nsquare = 0.4\n")
    report = tmp_path / "r.json"
    argv = ["replay", str(make_video("v.avi", n=2)), "--config", str(conf), "--report", str(report)]
    rc, _, _ = run([*argv, "--set", "perception.square=0.5", "--square", "0.6"], capsys)
    assert rc == 0
    st = json.loads(report.read_text())["summary"]["settings"]
    assert st["theta_safe"] == 0.3 and st["e2_history"] == 2 and st["square"] == 0.6  # flag > --set > file
    rc, _, err = run(
        ["replay", str(make_video("w.avi", n=2)), "--config", str(tmp_path / "none.toml")], capsys
    )
    one_line_error(rc, err, "none.toml")


def test_deterministic_mode_is_repeatable(tmp_path, make_video, fake_model, capsys):
    video = make_video("v.avi", "unsafe", n=8)
    runs = []
    for name in ("a.json", "b.json"):
        rc, _, _ = run(["replay", str(video), "--report", str(tmp_path / name)], capsys)
        assert rc == 0
        frames = json.loads((tmp_path / name).read_text())["frames"]
        runs.append([{k: v for k, v in f.items() if k != "timings_ms"} for f in frames])
    assert runs[0] == runs[1]


def test_truncated_video_is_reported_not_silently_short(tmp_path, make_video, fake_model, capsys):
    video = make_video("v.avi", n=30)
    cut = tmp_path / "cut.avi"
    cut.write_bytes(video.read_bytes()[: video.stat().st_size // 2])
    report = tmp_path / "r.json"
    rc, _, err = run(["replay", str(cut), "--report", str(report)], capsys)
    s = json.loads(report.read_text())["summary"]
    assert rc == 0 and 0 < s["frames"] < 30 and s["truncated"] is True
    assert f"ended after {s['frames']} of the 30 frames" in err and "truncated" in err
    rc, _, err = run(["replay", str(video), "--report", str(report), "--max-frames", "5"], capsys)
    assert rc == 0 and json.loads(report.read_text())["summary"]["truncated"] is False and err == ""


def test_truncated_mp4_is_one_line_without_ffmpeg_noise(tmp_path):
    """The console script, so that FFmpeg's own stderr ("moov atom not found") would show."""
    import subprocess
    import sys

    from payload import paths

    cut = tmp_path / "cut.mp4"
    cut.write_bytes(paths.sample_video().read_bytes()[:5000])
    r = subprocess.run([sys.executable, "-m", "payload", "replay", str(cut)], capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert r.stderr.startswith(f"payload replay: error: video {cut}: cannot be opened")
    assert "truncated" in r.stderr


def test_ctrl_c_keeps_the_report_and_video_of_the_frames_so_far(
    tmp_path, make_video, monkeypatch, fake_backend, capsys
):
    class Interrupted(fake_backend):
        def infer(self, frame):
            if self.calls == 5:
                raise KeyboardInterrupt  # what SIGINT raises in the main (inference) thread
            return super().infer(frame)

    meta = ModelMetadata(input_height=64, input_width=64, theta_safe=0.5, theta_danger=0.5)
    monkeypatch.setattr(replay, "open_model", lambda cfg: (Interrupted(64), meta, Path("fake")))
    report, out_video = tmp_path / "r.json", tmp_path / "a.avi"
    rc, out, err = run(
        ["replay", str(make_video("v.avi", n=12)), "--report", str(report), "--out", str(out_video)], capsys
    )
    assert rc == 130 and "Traceback" not in err
    assert f"interrupted after 5 frames; --report {report} and --out {out_video} hold those frames" in err
    data = json.loads(report.read_text())
    assert data["summary"]["interrupted"] is True and data["summary"]["frames"] == len(data["frames"]) == 5
    cap = cv2.VideoCapture(str(out_video))
    n = 0
    while cap.read()[0]:
        n += 1
    assert n == 5
    assert "frames   5 processed" in out


@pytest.mark.parametrize("flag", ["--report", "--out"])
def test_unwritable_outputs_fail_before_any_inference(tmp_path, make_video, fake_model, capsys, flag):
    video = make_video("v.avi")
    folder = tmp_path / "folder.mp4"
    folder.mkdir()
    for target, needle in ((folder, "is a folder"), (tmp_path / "no" / "r.mp4", "does not exist"),
                           (Path("/proc/payload-qa.mp4"), "cannot write there")):  # fmt: skip
        rc, _, err = run(["replay", str(video), flag, str(target)], capsys)
        one_line_error(rc, err, flag, str(target), needle)
    assert fake_model == []  # the model was never opened, no frame was run
    assert not (tmp_path / "no").exists()


def test_model_folder_and_bad_metadata(tmp_path, make_video, capsys):
    video = make_video("v.avi")
    rc, _, err = run(["replay", str(video), "--model", str(tmp_path)], capsys)
    one_line_error(rc, err, str(tmp_path), "is a folder")
    model = tmp_path / "m.tflite"
    model.write_bytes(FIXTURE_MODEL.read_bytes())
    (tmp_path / "m.json").write_text('{"classes": ["ground"], "safe_class": "safe"}')
    rc, _, err = run(["replay", str(video), "--model", str(model), "--backend", "litert"], capsys)
    err = "\n".join(line for line in err.splitlines() if "XNNPACK" not in line)
    one_line_error(rc, err, "m.json", "safe_class 'safe' is not one of classes ['ground']")
