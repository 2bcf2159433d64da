"""`python -m tools.sim view`: payload's decision at one pose, checked against the scene's labels."""

from __future__ import annotations

import pytest

from tests.sim.known_model import FIXTURE
from tools.sim.__main__ import main
from tools.sim.commands.view import decide_at
from tools.sim.scene import bright_pad_scene


@pytest.fixture(scope="module")
def scene():
    return bright_pad_scene(0, size_m=60.0, res_m=0.05, pad_centre_ne=(6.0, 4.0), pad_side_m=6.0)


def test_over_home_the_known_model_picks_the_bright_pad(scene):
    """Home is dark (unsafe), the pad 7 m north-east is the only bright ground: the landing pixel
    must be on the pad and the labels must agree it is safe."""
    r = decide_at(scene, 0.0, 0.0, 12.0, FIXTURE, "numpy")
    assert r.landing_ne is not None and r.landing_safe is True
    assert abs(r.landing_ne[0] - 6.0) < 3.0 and abs(r.landing_ne[1] - 4.0) < 3.0
    assert 0.0 < r.unsafe_fraction < 1.0 and r.truth_unsafe_fraction > 0.5


def test_over_dark_ground_only_there_is_no_site(scene):
    r = decide_at(scene, -20.0, -20.0, 6.0, FIXTURE, "numpy")  # the pad is out of view
    assert r.landing_px is None and r.landing_ne is None
    assert r.unsafe_fraction == 1.0


def test_the_command_prints_one_line_and_writes_the_picture(tmp_path, capsys):
    out = tmp_path / "view.png"
    rc = main(["view", "--scene", "pad", "--at", "0,0", "--alt", "12", "--model", str(FIXTURE),
               "--backend", "numpy", "--out", str(out)])  # fmt: skip
    text = capsys.readouterr().out
    assert rc == 0 and out.stat().st_size > 0
    assert "landing pixel" in text and "ground N" in text and "safe (clearance" in text


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--scene", "nowhere"], "--scene 'nowhere': expected"),
        (["--alt", "0"], "--alt must be > 0 m"),
        (["--model", "no/such.tflite"], "model no/such.tflite: no such file"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(argv, message, capsys):
    assert main(["view", "--backend", "numpy", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("python -m tools.sim view: error:") and message in err and "\n" not in err
