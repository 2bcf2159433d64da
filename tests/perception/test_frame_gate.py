"""Frame gate: degenerate frames are never judged safe, whatever the model says; real ground passes.

The model here calls every pixel safe (P(safe) = 1): without the gate a black frame is a SAFE
verdict with a landing pixel (what issue 11 found). Fuzz: thousands of degenerate frames through
`Perception.decide` (the one decision path of replay, validate and the service).
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from benchmarks.frame_gate import degenerate_frames, oblique_view
from payload.config import FrameGateConfig, PerceptionConfig
from payload.model.backend import InferenceResult, TensorSpec
from payload.model.metadata import ModelMetadata
from payload.perception.frame_gate import FrameGate
from payload.perception.pipeline import Perception

SIZE = 32
META = ModelMetadata(name="all-safe", input_height=SIZE, input_width=SIZE, theta_safe=0.5, theta_danger=0.5)
SPEC = TensorSpec("image", (1, SIZE, SIZE, 1), np.dtype(np.uint8), 1.0 / 255.0, 0)
REAL = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "real"
SAMPLE = Path(__file__).resolve().parents[2] / "payload" / "data" / "sample.mp4"


def all_safe() -> InferenceResult:
    probs = np.zeros((SIZE, SIZE, 2), np.float32)
    probs[..., 1] = 1.0
    return InferenceResult({}, probs, 0.0)


def perception(**kw: object) -> Perception:
    return Perception(META, PerceptionConfig(e1_kernel=3, e2_history=1), SPEC, FrameGateConfig(**kw))


def sample_frames(n: int = 20) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(SAMPLE))
    out = []
    while len(out) < n:
        ok, f = cap.read()
        if not ok:
            break
        out.append(f)
    cap.release()
    return out


def test_without_the_gate_an_all_safe_model_calls_a_black_frame_safe():
    """The failure the gate exists for (and proof the model here really calls everything safe)."""
    p = perception(enabled=False)
    d = p.decide(all_safe(), 0.0, (480, 640, 3), frame=np.zeros((480, 640, 3), np.uint8))
    assert d.square_safe and d.landing_px is not None


@pytest.mark.parametrize(
    "kind",
    [
        "black",
        "near-black",
        "white",
        "grey",
        "grey+noise",
        "v-stripes",
        "h-stripes",
        "noise",
        "blurred",
        "blurred-mild",
        "half-decoded",
        "flat-blocks",
    ],
)
def test_a_degenerate_frame_is_unsafe_with_no_landing_pixel(kind):
    base = sample_frames(1)[0]
    frame = degenerate_frames(np.random.default_rng(1), base=base)[kind]
    p = perception()
    d = p.decide(all_safe(), 0.0, frame.shape, frame=frame)
    assert d.gate_reason, kind
    assert not d.square_safe and d.landing_px is None and d.safety_prediction == 0.0


def test_real_sample_flight_frames_pass_the_gate():
    p = perception()
    frames = sample_frames(20)
    assert len(frames) == 20
    reasons = [p.decide(all_safe(), i / 10, f.shape, frame=f).gate_reason for i, f in enumerate(frames)]
    assert reasons == [""] * 20


@pytest.mark.shared("data/real/seneca")
def test_real_oblique_views_of_drone_frames_pass_the_gate():
    rng = np.random.default_rng(3)
    gate = FrameGate(FrameGateConfig(frozen_s=0))
    images = sorted((REAL / "seneca").glob("*.jpg"))[:6]
    assert images
    views = [oblique_view(cv2.imread(str(p)), rng, (640, 480)) for p in images for _ in range(4)]
    rejected = [gate.check(v, 0.0).reason for v in views]
    assert sum(bool(r) for r in rejected) <= 1, rejected  # < 5 % of 24 (the benchmark measures 0.07 %)


def test_a_frozen_picture_is_rejected_after_frozen_s_and_sensor_noise_is_not_frozen():
    base = sample_frames(1)[0]
    p = perception(frozen_s=0.5)
    times = np.arange(12) * 0.1
    frozen = [p.decide(all_safe(), t, base.shape, frame=base).gate_reason for t in times]
    assert frozen[:5] == [""] * 5 and set(frozen[6:]) == {"frozen"}  # unchanged since t = 0
    rng = np.random.default_rng(0)
    p = perception(frozen_s=0.5)
    hover = []
    for t in times:  # the same view with a sensor's noise: a hovering camera, not a frozen stream
        noisy = np.clip(base + rng.normal(0, 1.5, base.shape), 0, 255).astype(np.uint8)
        hover.append(p.decide(all_safe(), t, base.shape, frame=noisy).gate_reason)
    assert hover == [""] * 12


def test_a_frame_size_change_is_rejected_once():
    frames = sample_frames(3)
    p = perception()
    small = cv2.resize(frames[1], (320, 240))
    got = [
        p.decide(all_safe(), i, f.shape, frame=f).gate_reason
        for i, f in enumerate([frames[0], small, cv2.resize(frames[2], (320, 240))])
    ]
    assert got == ["", "frame size changed", ""]


def _fuzz_frames(rng: np.random.Generator, base: np.ndarray, n: int):
    """Degenerate frames of random kinds and sizes (uniform, stripes, noise, damage, tiny, odd shapes)."""
    kinds = list(degenerate_frames(rng, 64, 48, base=base))
    for i in range(n):
        h, w = (int(rng.integers(16, 120)), int(rng.integers(16, 160))) if i % 5 else (48, 64)
        choice = kinds[i % len(kinds)]
        f = degenerate_frames(rng, w, h, base=base)[choice]
        if i % 7 == 0:  # grey or BGRA sources
            f = cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) if i % 2 else cv2.cvtColor(f, cv2.COLOR_BGR2BGRA)
        yield choice, f


def test_fuzz_thousands_of_degenerate_frames_never_give_a_landing_pixel():
    rng = np.random.default_rng(11)
    base = sample_frames(1)[0]
    p = perception(frozen_s=0.3)
    passed: list[str] = []
    n = 0
    pool = list(_fuzz_frames(rng, base, 250))  # 250 distinct frames, each seen 8 times in shuffled order
    for i, j in enumerate(rng.permutation(np.tile(np.arange(len(pool)), 8))):
        kind, f = pool[j]
        d = p.decide(all_safe(), i * 0.05, f.shape, frame=f)
        n += 1
        if d.landing_px is not None or d.square_safe:
            passed.append(kind)
    assert n == 2000
    assert not passed, f"{len(passed)} degenerate frames judged safe: {sorted(set(passed))}"


def test_fuzz_frozen_sequences_of_a_real_frame_are_rejected_after_frozen_s():
    base = sample_frames(1)[0]
    p = perception(frozen_s=0.5)
    got = [p.decide(all_safe(), i * 0.05, base.shape, frame=base) for i in range(200)]
    assert all(d.landing_px is None for d in got[11:])  # 0.55 s and later


class _AllSafeBackend:
    """A backend whose every output pixel is safe (for `payload replay` through the CLI)."""

    name = "all-safe"
    detail = ""
    input = SPEC
    outputs = (TensorSpec("probs", (1, SIZE, SIZE, 2), np.dtype(np.float32), 0.0, 0),)

    def infer(self, _x: np.ndarray) -> InferenceResult:
        return all_safe()

    def close(self) -> None:
        pass


@pytest.mark.parametrize("kind", ["black", "white", "grey"])
def test_replay_of_a_degenerate_video_with_an_all_safe_model_is_unsafe(tmp_path, monkeypatch, capsys, kind):
    """Issue 11's first finding: a black 640x480 video gave `safety prediction 1.00 -> SAFE`."""
    from payload import cli
    from payload.commands import replay

    monkeypatch.setattr(replay, "open_model", lambda cfg: (_AllSafeBackend(), META, Path("all-safe")))
    frame = degenerate_frames(np.random.default_rng(0))[kind]
    video = tmp_path / f"{kind}.avi"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (640, 480))
    for _ in range(8):
        w.write(frame)
    w.release()
    report = tmp_path / "r.json"
    out_video = tmp_path / "annotated.avi"
    rc = cli.main(["replay", str(video), "--report", str(report), "--out", str(out_video)])
    out = capsys.readouterr().out
    assert rc == 0
    assert "safety prediction 0.00 -> UNSAFE" in out and "a landing pixel in 0 of 8 frames" in out
    assert "frames rejected as untrustworthy" in out
    data = json.loads(report.read_text())
    assert sum(data["summary"]["gate_rejected"].values()) == 8
    assert all(f["gate"] and f["landing_px"] is None for f in data["frames"])
    assert out_video.stat().st_size > 0


@pytest.mark.parametrize(
    "key,value",
    [
        ("frame_gate.max_dark_fraction", "1.5"),
        ("frame_gate.frozen_s", "-1"),
        ("frame_gate.dark_level", "250"),
        ("limits.max_off_nadir_deg", "95"),
        ("limits.min_height_m", "0"),
        ("camera.latency_ms", "-5"),
    ],
)
def test_bad_gate_and_limit_values_are_config_errors_naming_the_key(key, value):
    from payload.config import load_config
    from payload.errors import ConfigError

    with pytest.raises(ConfigError, match=key.split(".")[1]):
        load_config(None, [(key, value)])


def test_validate_of_a_black_video_with_an_all_safe_model_is_unsafe_in_every_setting(
    tmp_path, monkeypatch, capsys
):
    """validate goes through the same gate: a black video is unsafe for the configured setting and
    for every setting of the θs sweep, although the model calls every pixel safe."""
    from payload import cli
    from payload.commands import validate

    monkeypatch.setattr(validate, "open_model", lambda cfg: (_AllSafeBackend(), META, Path("all-safe")))
    video = tmp_path / "black.avi"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (640, 480))
    for _ in range(8):
        w.write(np.zeros((480, 640, 3), np.uint8))
    w.release()
    (tmp_path / "m.csv").write_text("video,label\nblack.avi,unsafe\n")
    report = tmp_path / "v.json"
    assert cli.main(["validate", str(tmp_path / "m.csv"), "--json", str(report)]) == 0
    data = json.loads(report.read_text())
    (entry,) = data["videos"]
    assert entry["safety_prediction"] == 0.0 and entry["correct"]
    assert all(p == 0.0 for combo in entry["sweep"].values() for p in combo.values())
