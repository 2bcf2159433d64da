"""Backends behind one interface: open_backend kinds, auto fallback and its reasons, missing packages.

No Edge TPU or libedgetpu exists here: the edgetpu paths are tested by simulating the library
(absent, present without a device, present with a device) around a real LiteRT interpreter.
"""

from __future__ import annotations

import logging
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from tflite_builder import TensorSpec as TS
from tflite_builder import single_op_model

from payload.errors import BackendUnavailable, InputError, ModelError
from payload.model import backends, probe
from payload.model.backend import InferenceResult
from payload.model.backends import open_backend

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "models"
SMALL = FIXTURES / "unet_3stage.tflite"  # 256x256x1 -> 256x256x2 softmax
LOGISTIC = FIXTURES / "unet_logistic.tflite"  # 256x256x1 -> 256x256x1 sigmoid


@pytest.fixture(scope="module")
def frame() -> np.ndarray:
    rng = np.random.default_rng(7)
    return rng.integers(0, 256, (256, 256, 1), dtype=np.uint8)


@pytest.fixture
def no_libedgetpu(monkeypatch):
    """As on a machine without the Coral runtime (whatever this one has)."""

    def cdll(name, *a, **k):
        raise OSError(f"{name}: cannot open shared object file: No such file or directory")

    monkeypatch.setattr(backends.ctypes, "CDLL", cdll)


@pytest.fixture
def no_litert(monkeypatch):
    """As if ai-edge-litert were not installed: its import raises ImportError."""
    for name in list(sys.modules):
        if name == "ai_edge_litert" or name.startswith("ai_edge_litert."):
            monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "ai_edge_litert", None)
    monkeypatch.setitem(sys.modules, "ai_edge_litert.interpreter", None)


def check_result(result: InferenceResult, backend, channels: int) -> None:
    spec = backend.outputs[0]
    assert list(result.outputs) == [o.name for o in backend.outputs]
    raw = result.outputs[spec.name]
    assert raw.shape == (1, 256, 256, channels) and raw.dtype == np.uint8
    assert result.probabilities.shape == (256, 256, channels)
    assert result.probabilities.dtype == np.float32
    expected = spec.scale * (raw[0].astype(np.float32) - spec.zero_point)
    np.testing.assert_array_equal(result.probabilities, expected)
    assert result.invoke_ms > 0


def test_litert_runs_a_frame_with_or_without_batch_dim(frame):
    with open_backend(SMALL, "litert", threads=1) as b:
        assert b.name == "litert" and "xnnpack" in b.detail
        assert b.input.shape == (1, 256, 256, 1) and b.input.dtype == np.uint8
        r1 = b.infer(frame)
        r2 = b.infer(frame[None])
    check_result(r1, b, 2)
    np.testing.assert_array_equal(r1.outputs[b.outputs[0].name], r2.outputs[b.outputs[0].name])
    # a softmax head: the two class probabilities sum to 1 within the output quantization
    assert np.abs(r1.probabilities.sum(-1) - 1).max() <= 2 / 256


def test_litert_reference_resolver(frame):
    with open_backend(LOGISTIC, "litert", resolver="ref") as b:
        assert "BUILTIN_REF" in b.detail
        check_result(b.infer(frame), b, 1)


def test_numpy_backend_same_interface(frame):
    with open_backend(SMALL, "numpy") as b:
        assert b.name == "numpy"
        assert b.input.shape == (1, 256, 256, 1)
        check_result(b.infer(frame), b, 2)


@pytest.mark.parametrize("kind", ["litert", "numpy"])
def test_wrong_frames_are_input_errors(kind):
    b = open_backend(SMALL, kind)
    with pytest.raises(InputError, match="is uint8, got a float32 array"):
        b.infer(np.zeros((256, 256, 1), np.float32))
    wants = r"wants shape \[1, 256, 256, 1\] \(batch dim optional\), got \[256, 256\]"
    with pytest.raises(InputError, match=wants):
        b.infer(np.zeros((256, 256), np.uint8))


@pytest.mark.parametrize("kind", ["litert", "numpy", "auto"])
def test_corrupt_and_missing_models_are_model_errors(tmp_path, kind, no_libedgetpu):
    data = SMALL.read_bytes()
    bad = tmp_path / "bad.tflite"
    bad.write_bytes(data[: len(data) // 3])
    with pytest.raises(ModelError):
        open_backend(bad, kind)
    bad.write_bytes(b"not a model at all")
    with pytest.raises(ModelError):
        open_backend(bad, kind)
    with pytest.raises(ModelError, match="no such file"):
        open_backend(tmp_path / "absent.tflite", kind)


def test_unknown_kind_and_resolver():
    with pytest.raises(BackendUnavailable, match="unknown backend 'gpu'"):
        open_backend(SMALL, "gpu")
    with pytest.raises(BackendUnavailable, match="unknown LiteRT resolver"):
        open_backend(SMALL, "litert", resolver="fast")


def test_edgetpu_without_libedgetpu_says_what_to_install(tmp_path, no_libedgetpu):
    model = tmp_path / "m.tflite"
    shutil.copy(SMALL, model)
    shutil.copy(SMALL, tmp_path / "m_edgetpu.tflite")
    missing = r"libedgetpu\.so\.1 is not installed \(install libedgetpu1-std"
    with pytest.raises(BackendUnavailable, match=missing):
        open_backend(model, "edgetpu")


def test_edgetpu_needs_a_compiled_model(tmp_path):
    model = tmp_path / "m.tflite"
    shutil.copy(SMALL, model)
    with pytest.raises(BackendUnavailable, match=r"m_edgetpu\.tflite is not beside it"):
        open_backend(model, "edgetpu")


def test_edgetpu_library_without_a_device(tmp_path, monkeypatch):
    model = tmp_path / "m.tflite"
    shutil.copy(SMALL, model)
    shutil.copy(SMALL, tmp_path / "m_edgetpu.tflite")
    lite = backends.import_litert()
    monkeypatch.setattr(backends.ctypes, "CDLL", lambda name: object())

    def load_delegate(library, options=None):
        raise ValueError("Failed to load delegate from libedgetpu.so.1")

    monkeypatch.setattr(lite, "load_delegate", load_delegate)
    with pytest.raises(BackendUnavailable, match="no Edge TPU usb:0 usable: Failed to load delegate"):
        open_backend(model, "edgetpu", device="usb:0")


def test_edgetpu_passes_the_delegate_and_runs_the_compiled_twin(tmp_path, monkeypatch, frame):
    """With a (simulated) device: the compiled twin is opened with the delegate for that device."""
    model = tmp_path / "m.tflite"
    shutil.copy(SMALL, model)
    shutil.copy(SMALL, tmp_path / "m_edgetpu.tflite")
    lite = backends.import_litert()
    seen = {}
    token = object()
    real = lite.Interpreter

    def load_delegate(library, options=None):
        seen["delegate"] = (library, options)
        return token

    def interpreter(**kwargs):
        seen["model"] = Path(kwargs["model_path"]).name
        seen["delegates"] = kwargs.pop("experimental_delegates")
        return real(**kwargs)  # the CPU stands in for the TPU

    monkeypatch.setattr(backends.ctypes, "CDLL", lambda name: object())
    monkeypatch.setattr(lite, "load_delegate", load_delegate)
    monkeypatch.setattr(lite, "Interpreter", interpreter)
    # the simulated device exists in this process only: auto's child-process probe would not see it
    # (the probe itself: tests/model/test_backend_probe.py)
    monkeypatch.setattr(probe, "probe", lambda *args, **kwargs: None)
    with open_backend(model, "auto", device="pci:0") as b:
        assert b.name == "edgetpu"
        check_result(b.infer(frame), b, 2)
    assert seen == {
        "delegate": ("libedgetpu.so.1", {"device": "pci:0"}),
        "model": "m_edgetpu.tflite",
        "delegates": [token],
    }


def test_compiled_model_is_recognised_by_its_custom_op(tmp_path):
    compiled = tmp_path / "plain_name.tflite"
    compiled.write_bytes(SMALL.read_bytes() + b"edgetpu-custom-op")
    assert backends.compiled_model_for(compiled) == compiled


def test_auto_falls_back_to_litert_and_says_why(tmp_path, no_libedgetpu, caplog, frame):
    model = tmp_path / "m.tflite"
    shutil.copy(SMALL, model)
    shutil.copy(SMALL, tmp_path / "m_edgetpu.tflite")
    with caplog.at_level(logging.INFO, logger="payload.model.backends"):
        b = open_backend(model, "auto")
    assert b.name == "litert"
    assert b.notes == [
        "edgetpu not used: libedgetpu.so.1 is not installed "
        "(install libedgetpu1-std from the Coral apt repository)"
    ]
    assert "backend edgetpu not used: libedgetpu.so.1 is not installed" in caplog.text
    assert "backend auto: running litert (xnnpack, 2 threads)" in caplog.text
    check_result(b.infer(frame), b, 2)


def test_without_litert_numpy_still_runs(no_litert, frame):
    with pytest.raises(BackendUnavailable, match=r"ai-edge-litert is not installed \(pip install"):
        open_backend(SMALL, "litert")
    with pytest.raises(BackendUnavailable, match="ai-edge-litert is not installed"):
        open_backend(SMALL, "edgetpu")
    b = open_backend(SMALL, "auto")
    assert b.name == "numpy"
    assert [n.split(":")[0] for n in b.notes] == ["edgetpu not used", "litert not used"]
    check_result(b.infer(frame), b, 2)


def float_model(tmp_path) -> Path:
    """A float32 ADD: LiteRT runs it, the 8-bit numpy emulator must refuse it."""
    a, c = TS("a", (1, 4), "float32"), TS("c", (1, 4), "float32")
    path = tmp_path / "float.tflite"
    b = TS("b", (1, 4), "float32", data=np.ones((1, 4), np.float32))
    path.write_bytes(single_op_model("ADD", [a, b], [c]))
    return path


def test_model_only_litert_can_load(tmp_path, no_libedgetpu):
    path = float_model(tmp_path)
    with pytest.raises(ModelError):
        open_backend(path, "numpy")
    b = open_backend(path, "auto")
    assert b.name == "litert"


def test_model_no_available_backend_can_load(tmp_path, no_litert):
    path = float_model(tmp_path)
    with pytest.raises(ModelError, match=r"no backend can run float\.tflite: .*numpy: "):
        open_backend(path, "auto")


def test_runtime_never_imports_tensorflow_or_litert_for_numpy(tmp_path):
    """The numpy path in a fresh interpreter where importing either package would fail."""
    code = f"""
import sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in ('tensorflow', 'ai_edge_litert', 'keras'):
            raise ImportError('blocked ' + name)
sys.meta_path.insert(0, Block())
import numpy as np
from payload.model.backends import open_backend
b = open_backend({str(SMALL)!r}, 'auto')
r = b.infer(np.zeros((256, 256, 1), np.uint8))
print(b.name, r.probabilities.shape)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "numpy (256, 256, 2)"


def test_numpy_backend_sets_the_blas_thread_count():
    before = backends.blas_threads()
    if before is None:
        pytest.skip("numpy is not linked against OpenBLAS here (the wheels are)")
    try:
        backends.NumpyBackend(SMALL, threads=2)
        assert backends.blas_threads() == 2
        b = open_backend(SMALL, "numpy", threads=2)  # `threads` is LiteRT's; numpy's BLAS gets 1
        assert backends.blas_threads() == 1 and b.detail == "numpy emulator (1 BLAS thread)"
    finally:
        backends.blas_threads(before)
