"""`python -m tools.sim profile`: a model's judgement of a scene by height, scored against the labels."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.sim.known_model import FIXTURE
from tools.sim.__main__ import main
from tools.sim.commands.profile import profile, table
from tools.sim.commands.view import ViewResult, judge
from tools.sim.scene import bright_pad_scene


def _view(truth_safe: np.ndarray, unsafe: np.ndarray, landing_safe: bool | None) -> ViewResult:
    """A decided view with the given label and payload masks (landing None: no site)."""
    px = None if landing_safe is None else (1.0, 1.0)
    return ViewResult(
        px, 1.0 if px else None, (0.0, 0.0) if px else None, landing_safe, None,
        float(unsafe.mean()), float((~truth_safe).mean()), "", np.zeros((2, 4, 3), np.uint8),
        unsafe, truth_safe,
    )  # fmt: skip


def test_shares_are_pooled_over_the_pixels_of_all_views():
    """Two views of 8 pixels: 6 + 2 safe label pixels of which 1 + 2 called unsafe (3/8), 2 + 6
    unsafe label pixels of which 1 + 0 called safe (1/8); one safe landing, one unsafe."""
    t1 = np.array([[1, 1, 1, 1], [1, 1, 0, 0]], bool)
    u1 = np.array([[1, 0, 0, 0], [0, 0, 1, 0]], bool)
    t2 = np.array([[1, 1, 0, 0], [0, 0, 0, 0]], bool)
    u2 = np.array([[1, 1, 1, 1], [1, 1, 1, 1]], bool)
    views = {(1.0, 0.0): _view(t1, u1, True), (2.0, 0.0): _view(t2, u2, False)}
    rows = profile([("s", 1.0, 0.0), ("s", 2.0, 0.0)], [5.0], lambda _s, n, e, _a: views[(n, e)])
    (r,) = rows
    assert (r.alt_m, r.views) == (5.0, 2)
    assert r.safe_called_unsafe == pytest.approx(3 / 8) and r.unsafe_called_safe == pytest.approx(1 / 8)
    assert r.labels_unsafe == pytest.approx((2 / 8 + 6 / 8) / 2)
    assert r.payload_unsafe == pytest.approx((2 / 8 + 8 / 8) / 2)
    assert (r.landing_safe, r.landing_unsafe, r.no_site) == (1, 1, 0)
    assert "| 5 m | 2 | 50% | 62% | 38% | 12% | 1 / 1 / 0 |" in table(rows)


def test_no_such_ground_in_view_is_a_dash_not_a_zero():
    all_safe = np.ones((2, 4), bool)
    rows = profile([("s", 0.0, 0.0)], [3.0], lambda *_: _view(all_safe, ~all_safe, None))
    assert rows[0].unsafe_called_safe is None and rows[0].no_site == 1
    assert "| 3 m | 1 | 0% | 0% | 0% | - | 0 / 0 / 1 |" in table(rows)


def test_the_known_model_over_the_pad_scene_judges_by_brightness():
    """P(safe) = sigmoid(0.05 (grey - 128)): the bright pad safe, the dark ground unsafe, so over
    the pad the errors are few (the rim, bright grains of the dark texture) and the landing pixel is
    on the pad; an inverted model would get most of both wrong."""
    scene = bright_pad_scene(0, size_m=60.0, res_m=0.05, pad_centre_ne=(6.0, 4.0), pad_side_m=6.0)
    with judge(FIXTURE, "numpy") as decide:
        (r,) = profile([(scene, 6.0, 4.0)], [12.0], decide)
    assert r.landing_safe == 1 and r.landing_unsafe == 0
    assert r.unsafe_called_safe < 0.1 and r.safe_called_unsafe < 0.2  # measured 0.05, 0.09
    assert 0.5 < r.labels_unsafe < 1.0


def test_the_command_prints_the_table_and_writes_json(tmp_path, capsys):
    out = tmp_path / "p.json"
    rc = main(["profile", "--scene", "pad", "--seeds", "2", "--alts", "12,6", "--model", str(FIXTURE),
               "--backend", "numpy", "--json", str(out)])  # fmt: skip
    text = capsys.readouterr().out
    assert rc == 0 and "| 12 m | 2 |" in text and "| 6 m | 2 |" in text
    report = json.loads(out.read_text())
    assert [r["alt_m"] for r in report["rows"]] == [12.0, 6.0] and len(report["points_ne"]) == 2


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--alts", "12,x"], "--alts '12,x': expected comma-separated heights"),
        (["--alts", "12,0"], "every height must be > 0 m"),
        (["--seeds", "0"], "--seeds must be >= 1"),
        (["--model", "no/such.tflite"], "model no/such.tflite: no such file"),
        (["--scene", "nowhere"], "--scene 'nowhere': expected"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(argv, message, capsys):
    assert main(["profile", "--backend", "numpy", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("python -m tools.sim profile: error:") and message in err and "\n" not in err
