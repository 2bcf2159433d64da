"""The isolated inference worker: results, crash -> restart, stuck invoke -> watchdog, CPU fallback."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from payload.service.inference import BackendSpec, InferenceSupervisor
from tests.fakes.service import SIZE, FakeRecipe

X = np.full((1, SIZE, SIZE, 1), 200, np.uint8)


def _sup(recipes, **kw):
    events = []
    kw.setdefault("backoff_s", (0.05, 0.1))
    sup = InferenceSupervisor(recipes, on_event=lambda k, d: events.append((k, d)), **kw)
    return sup, events


def test_worker_runs_the_backend_in_another_process():
    sup, events = _sup([FakeRecipe()])
    try:
        res = sup.infer(X)
        assert res is not None
        np.testing.assert_allclose(res.probabilities[..., 1], 200 / 255, rtol=1e-6)
        assert sup.backend_name == "fake" and sup.input.shape == (1, SIZE, SIZE, 1)
        assert sup._proc.pid != __import__("os").getpid()
        assert [k for k, _ in events] == ["ready"]
    finally:
        sup.close()
    assert not sup.running


def test_crash_restarts_the_worker(tmp_path):
    sup, events = _sup([FakeRecipe(mode="crash_once", after=2, marker=str(tmp_path / "m"))], max_restarts=3)
    try:
        assert sup.infer(X) is not None
        assert sup.infer(X) is None  # the worker os._exit()s here
        assert ("restart" in [k for k, _ in events]) and "exit 7" in events[-1][1]
        deadline = time.monotonic() + 30
        while sup.infer(X) is None and time.monotonic() < deadline:
            pass
        assert sup.generation == 2 and sup.level == 0 and sup.failures == 0
    finally:
        sup.close()


def test_stuck_invoke_is_killed_by_the_watchdog(tmp_path):
    sup, events = _sup([FakeRecipe(mode="hang_once", after=1, marker=str(tmp_path / "m"))], watchdog_s=0.5)
    try:
        assert sup.ensure()
        t0 = time.monotonic()
        assert sup.infer(X) is None
        assert 0.4 < time.monotonic() - t0 < 30.0  # not before the 0.5 s watchdog; a hang would be 1 h
        assert "watchdog" in events[-1][1]
        deadline = time.monotonic() + 30
        while sup.infer(X) is None and time.monotonic() < deadline:
            pass
        assert sup.generation == 2
    finally:
        sup.close()


def test_repeated_failures_fall_back_to_the_next_backend():
    recipes = [FakeRecipe(label="tpu", mode="crash", after=1), FakeRecipe(label="cpu")]
    sup, events = _sup(recipes, max_restarts=2)
    try:
        results = [sup.infer(X) for _ in range(6)]
        assert results[-1] is not None
        assert sup.level == 1 and sup.backend_name == "cpu"
        kinds = [k for k, _ in events]
        assert kinds.count("fallback") == 1 and kinds.index("fallback") > kinds.index("restart")
    finally:
        sup.close()


def test_open_failure_counts_as_failure_and_falls_back():
    sup, events = _sup([FakeRecipe(label="tpu", mode="fail_open"), FakeRecipe(label="cpu")], max_restarts=2)
    try:
        assert not sup.ensure()
        assert "no such device" in events[-1][1]
        assert not sup.ensure()
        assert sup.level == 1 and sup.ensure() and sup.backend_name == "cpu"
    finally:
        sup.close()


def test_close_interrupts_a_back_off_quickly():
    sup, _ = _sup([FakeRecipe(mode="fail_open")], backoff_s=(30.0, 30.0), max_restarts=99)
    assert not sup.ensure()
    t0 = time.monotonic()
    import threading

    threading.Timer(0.2, sup.close).start()
    assert not sup.ensure()  # would wait 30 s
    assert time.monotonic() - t0 < 15.0  # far below the 30 s back-off, with room for a loaded machine


def test_backend_spec_fallbacks():
    assert [s.kind for s in BackendSpec("m.tflite", "auto").cpu_fallbacks()] == ["litert", "numpy"]
    assert [s.kind for s in BackendSpec("m.tflite", "edgetpu").cpu_fallbacks()] == ["litert", "numpy"]
    assert [s.kind for s in BackendSpec("m.tflite", "litert").cpu_fallbacks()] == ["numpy"]
    assert BackendSpec("m.tflite", "numpy").cpu_fallbacks() == []


def test_real_backend_spec_missing_model_reports_why():
    sup, events = _sup([BackendSpec("/nonexistent/model.tflite", "numpy")], max_restarts=1)
    try:
        assert not sup.ensure()
        assert "no such file" in events[-1][1]
    finally:
        sup.close()


@pytest.mark.parametrize("recipes", [[]])
def test_needs_a_recipe(recipes):
    with pytest.raises(ValueError):
        InferenceSupervisor(recipes)


FIXTURE = Path(__file__).resolve().parents[2] / "tests" / "fixtures" / "models" / "unet_3stage.tflite"


def test_worker_result_equals_the_in_process_backend_exactly():
    from payload.model.backends import open_backend

    direct = open_backend(FIXTURE, "numpy")
    x = np.random.default_rng(3).integers(0, 256, direct.input.shape).astype(direct.input.dtype)
    want = direct.infer(x)
    sup, _ = _sup([BackendSpec(str(FIXTURE), "numpy")], watchdog_s=30)
    try:
        got = sup.infer(x)
    finally:
        sup.close()
    assert got is not None
    np.testing.assert_array_equal(got.probabilities, want.probabilities)
    name = direct.outputs[0].name
    np.testing.assert_array_equal(got.outputs[name], want.outputs[name])  # shipped raw, dequantized here
