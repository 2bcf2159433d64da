"""A native runtime that crashes while a backend is opened: reported and skipped, never fatal.

The crashing runtime is a stand-in `ai_edge_litert` package put first on the child's path
(PYTHONPATH): its Interpreter aborts (SIGABRT, as the Coral runtime's failed checks do),
segfaults (SIGSEGV, as LiteRT did under qemu) or hangs. This process keeps the real LiteRT.
"""

from __future__ import annotations

import shutil
import textwrap
from pathlib import Path

import pytest

from payload import cli
from payload.errors import BackendUnavailable, ModelError
from payload.model import probe
from payload.model.backends import open_backend

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "models"
SMALL = FIXTURES / "unet_3stage.tflite"

RUNTIMES = {
    "abort": "import os\nos.abort()",
    "segfault": "import ctypes\nctypes.string_at(0)",
    "hang": "import time\ntime.sleep(60)",
}


@pytest.fixture
def broken_litert(tmp_path, monkeypatch):
    """`broken_litert("abort")`: child processes import an ai_edge_litert whose Interpreter does that."""

    def install(how: str) -> None:
        pkg = tmp_path / "fake_site" / "ai_edge_litert"
        pkg.mkdir(parents=True, exist_ok=True)
        (pkg / "__init__.py").write_text("")
        body = textwrap.indent(RUNTIMES[how], "        ")
        (pkg / "interpreter.py").write_text(
            "class OpResolverType:\n    AUTO = BUILTIN_REF = BUILTIN_WITHOUT_DEFAULT_DELEGATES = 0\n\n\n"
            f"class Interpreter:\n    def __init__(self, **kwargs):\n{body}\n"
        )
        monkeypatch.setenv("PYTHONPATH", str(pkg.parent))

    return install


@pytest.fixture
def model(tmp_path) -> Path:
    path = tmp_path / "m.tflite"
    shutil.copy(SMALL, path)
    return path


@pytest.mark.parametrize(("how", "signal"), [("abort", "SIGABRT"), ("segfault", "SIGSEGV")])
def test_auto_reports_and_skips_a_runtime_that_crashes(broken_litert, model, how, signal):
    broken_litert(how)
    b = open_backend(model, "auto")
    assert b.name == "numpy"  # this process is alive and fell back as for an ordinary error
    edgetpu, litert = b.notes
    assert edgetpu.startswith("edgetpu not used: no Edge TPU model")
    assert litert.startswith(f"litert not used: litert crashed ({signal}) while opening it")
    assert b.infer(__import__("numpy").zeros((256, 256, 1), "uint8")).probabilities.shape == (256, 256, 2)


def test_a_chosen_backend_that_crashes_is_an_error_not_a_crash(broken_litert, model):
    broken_litert("segfault")
    with pytest.raises(BackendUnavailable, match=r"litert crashed \(SIGSEGV\)"):
        open_backend(model, "litert", probe=True)


def test_a_runtime_that_hangs_is_given_up_on(broken_litert, model, monkeypatch):
    broken_litert("hang")
    monkeypatch.setattr(probe, "PROBE_TIMEOUT_S", 3.0)
    b = open_backend(model, "auto")
    assert b.name == "numpy" and "litert did not open and run one frame within 3 s" in b.notes[1]


def test_the_probe_passes_a_working_runtime_and_its_ordinary_errors_through(model, tmp_path):
    probe.probe(model, "litert", threads=1)  # the real LiteRT: opens and runs a frame
    bad = tmp_path / "bad.tflite"
    bad.write_bytes(b"TFL3" + b"\x00" * 64)
    with pytest.raises(ModelError, match=r"bad\.tflite: LiteRT cannot load it"):
        probe.probe(bad, "litert")
    with pytest.raises(BackendUnavailable, match="threads must be >= 1"):
        probe.probe(model, "litert", threads=0)


def test_replay_survives_a_crashing_runtime(broken_litert, model, tmp_path, capsys):
    """--backend auto runs on numpy; --backend litert is one error line and exit 2."""
    import cv2
    import numpy as np

    video = tmp_path / "v.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 48))
    for _ in range(2):
        writer.write(np.full((48, 64, 3), 200, np.uint8))
    writer.release()
    broken_litert("abort")
    assert cli.main(["replay", str(video), "--model", str(model), "--backend", "auto"]) == 0
    out, _ = capsys.readouterr()
    assert "numpy" in out
    assert cli.main(["replay", str(video), "--model", str(model), "--backend", "litert"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("payload replay: error: ") and "crashed (SIGABRT)" in err[0]


def test_signal_names():
    assert probe.signal_name(-11) == "SIGSEGV" and probe.signal_name(-6) == "SIGABRT"
    assert probe.signal_name(1) == "exit status 1"
