"""The `payload` command line: every verb listed and documented, and only the verb run is imported."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from payload.cli import COMMANDS, main

REPO = Path(__file__).resolve().parents[1]

PROBE = """
import json, sys
from payload.cli import main
rc = main(sys.argv[1:])
heavy = sorted(m for m in ("numpy", "cv2", "tensorflow", "payload.commands.replay") if m in sys.modules)
print(json.dumps({"rc": rc, "heavy": heavy}), file=sys.stderr)
"""


def probe(*argv: str) -> dict:
    """Run `payload ARGV` in a fresh interpreter; its exit status and which heavy modules it loaded."""
    out = subprocess.run(
        [sys.executable, "-c", PROBE, *argv], cwd=REPO, capture_output=True, text=True, timeout=120
    )
    return json.loads(out.stderr.strip().splitlines()[-1])


def test_config_default_imports_neither_numpy_nor_cv2():
    assert probe("config", "--default") == {"rc": 0, "heavy": []}


def test_the_module_list_is_honest():
    """The probe would see numpy if a command imported it: `payload info` needs numpy."""
    result = probe("info", str(REPO / "tests" / "fixtures" / "models" / "unet_3stage.tflite"))
    assert result["rc"] == 0 and "numpy" in result["heavy"]


def test_help_lists_every_command(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = " ".join(capsys.readouterr().out.split())  # help text is wrapped
    for name, help_text in COMMANDS.items():
        assert f"{name} {help_text}" in out


@pytest.mark.parametrize("verb", list(COMMANDS))
def test_every_command_has_help(verb, capsys):
    with pytest.raises(SystemExit) as exc:
        main([verb, "--help"])
    assert exc.value.code == 0
    assert f"payload {verb}" in capsys.readouterr().out
