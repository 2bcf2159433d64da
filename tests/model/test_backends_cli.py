"""`payload infer`: input checks, every output saved raw under its tensor name, backend reported."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from payload.cli import main
from payload.model import backends
from payload.model.backends import open_backend

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "models"
MODEL = FIXTURES / "unet_logistic.tflite"  # uint8[1,256,256,1] -> uint8[1,256,256,1]


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def frame() -> np.ndarray:
    return np.random.default_rng(3).integers(0, 256, (1, 256, 256, 1), dtype=np.uint8)


@pytest.mark.parametrize("backend", ["numpy", "litert"])
def test_infer_saves_raw_outputs_under_tensor_names(capsys, tmp_path, frame, backend):
    src, dst = tmp_path / "in.npy", tmp_path / "out.npz"
    np.save(src, frame[0])  # batch dim optional
    code, out, err = run(capsys, "infer", MODEL, "--input", src, "--output", dst, "--backend", backend,
                         "--threads", "1", "--resolver", "ref")  # fmt: skip
    assert code == 0, err
    assert f"backend: {backend}" in out and "invoke: " in out
    saved = np.load(dst)
    expected = open_backend(MODEL, "litert", resolver="ref").infer(frame).outputs
    assert sorted(saved.files) == sorted(expected)
    for name, value in expected.items():
        assert saved[name].dtype == value.dtype
        np.testing.assert_array_equal(saved[name], value)


def test_infer_auto_reports_why_others_were_skipped(capsys, tmp_path, frame, monkeypatch):
    def no_library(name):
        raise OSError(f"{name}: cannot open shared object file")

    monkeypatch.setattr(backends.ctypes, "CDLL", no_library)  # as on a machine without a Coral
    src, dst = tmp_path / "in.npy", tmp_path / "out.npz"
    np.save(src, frame)
    code, out, _ = run(capsys, "infer", MODEL, "-i", src, "-o", dst)
    assert code == 0
    assert "note: edgetpu not used: " in out
    assert "backend: litert (xnnpack, 2 threads)" in out


@pytest.mark.parametrize(
    ("value", "message"),
    [
        (np.zeros((1, 256, 256, 1), np.float32), "input 'serving_default_image:0' is uint8, got a float32"),
        (np.zeros((1, 128, 128, 1), np.uint8), "wants shape [1, 256, 256, 1] (batch dim optional), got"),
    ],
)
def test_infer_rejects_wrong_tensors(capsys, tmp_path, value, message):
    src = tmp_path / "in.npy"
    np.save(src, value)
    code, out, err = run(capsys, "infer", MODEL, "-i", src, "-o", tmp_path / "o.npz", "-b", "numpy")
    assert code == 2 and out == ""
    assert err.startswith("payload infer: error: ") and message in err and err.count("\n") == 1
    assert not (tmp_path / "o.npz").exists()


def test_infer_bad_input_files(capsys, tmp_path):
    code, _, err = run(capsys, "infer", MODEL, "-i", tmp_path / "none.npy", "-o", tmp_path / "o.npz")
    assert code == 2 and "input " in err and "no such file" in err
    junk = tmp_path / "junk.npy"
    junk.write_bytes(b"not numpy")
    code, _, err = run(capsys, "infer", MODEL, "-i", junk, "-o", tmp_path / "o.npz")
    assert code == 2 and "not a readable .npy array" in err
    pickled = tmp_path / "obj.npy"
    np.save(pickled, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    code, _, err = run(capsys, "infer", MODEL, "-i", pickled, "-o", tmp_path / "o.npz")
    assert code == 2 and "not a readable .npy array" in err


def test_infer_bad_model_and_threads(capsys, tmp_path, frame):
    src = tmp_path / "in.npy"
    np.save(src, frame)
    bad = tmp_path / "bad.tflite"
    bad.write_bytes(MODEL.read_bytes()[:1000])
    code, _, err = run(capsys, "infer", bad, "-i", src, "-o", tmp_path / "o.npz", "-b", "numpy")
    assert code == 2 and err.startswith("payload infer: error: ")
    code, _, err = run(capsys, "infer", MODEL, "-i", src, "-o", tmp_path / "o.npz", "--threads", "0")
    assert code == 2 and "--threads must be >= 1" in err


def test_bench_runs_the_inference_benchmark(capsys):
    """`payload bench` drives benchmarks/inference.py: each backend in its own process, JSON out."""
    model = FIXTURES / "unet_3stage.tflite"
    args = ["--repeats", "1", "--warmup", "0", "--backends", "numpy,xnnpack1", "--json"]
    code, out, err = run(capsys, "bench", "inference", "--model", model, *args)
    assert code == 0, err
    d = json.loads(out)
    assert set(d["results"]) == {"numpy", "xnnpack1"}
    for r in d["results"].values():
        assert r["median_ms"] > 0 and r["peak_rss_mb"] > 10 and len(r["times_ms"]) == 1
    ms = {name: r["median_ms"] for name, r in d["results"].items()}
    assert d["ratios"]["numpy/xnnpack1"] == ms["numpy"] / ms["xnnpack1"]


def test_bench_unknown_suite(capsys):
    code, _, err = run(capsys, "bench", "nope")
    assert code == 2 and "benchmark 'nope' not found" in err and "inference" in err


def test_infer_model_errors_name_the_file(capsys, tmp_path, frame):
    src = tmp_path / "in.npy"
    np.save(src, frame)
    empty = tmp_path / "empty.tflite"
    empty.write_bytes(b"")
    code, _, err = run(capsys, "infer", empty, "-i", src, "-o", tmp_path / "o.npz", "-b", "numpy")
    assert code == 2 and err == f"payload infer: error: model {empty}: model file is empty\n"
    for kind in ("numpy", "litert", "auto"):
        code, _, err = run(capsys, "infer", tmp_path, "-i", src, "-o", tmp_path / "o.npz", "-b", kind)
        assert code == 2, kind
        assert err == f"payload infer: error: model {tmp_path}: is a folder, not a .tflite file\n"
