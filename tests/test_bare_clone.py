"""The checkout as a user's clone has it: no ../shared beside it. CI reaches this through the
README's test command (it is part of the suite), so a test that needs ../shared without saying
so (`@pytest.mark.shared`, tests/conftest.py) fails CI here instead of failing for the next user.

It copies the working tree (not `.git`, `.venv` or caches) to a temporary folder with nothing
beside it and runs there: the suite (see `BARE_RUN` for what and why) and the README's main
job, `payload replay` with no arguments (`--max-frames` keeps it short). Where ../shared is
absent this test is skipped: the suite itself is then the bare run. A static check, run
everywhere, finds test files that spell a ../shared path without the marker.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOT_COPIED = shutil.ignore_patterns(
    ".git", ".venv", "build", "dist", "out", "*.egg-info", "__pycache__", ".pytest_cache", ".hypothesis",
    ".ruff_cache", "mutants",
)  # fmt: skip
# What runs in the copy: the suite but its `slow` tests (today one 100 s TensorFlow training run
# and one 512x512 fixture check, on generated data only). Measured on the 2-core VM under heavy
# load (load average 12): the whole suite took 407 s in the copy, 106 s of it the training test.
# A slow test that reads ../shared is still caught by the static check below, as any test is.
BARE_RUN: tuple[str, ...] = ("-m", "not slow")
# how a test file names the reference folder: "../shared", ".../shared/...", a "shared" path part
NAMES_SHARED = re.compile(r"""\.\./shared\b|/shared['"/]|['"]shared['"]""")


def bare_copy(dest: Path) -> Path:
    """The working tree copied to `dest/payload`, with no `shared/` beside it."""
    copy = dest / "payload"
    shutil.copytree(ROOT, copy, ignore=NOT_COPIED)
    assert not (copy.parent / "shared").exists()
    return copy


def clean_env() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if k not in ("PAYLOAD_MODELS", "PYTHONPATH")}


@pytest.mark.shared(".")
def test_the_suite_and_the_readme_replay_pass_without_shared(tmp_path):
    copy = bare_copy(tmp_path / "clone")
    report = tmp_path / "replay.json"
    replay = subprocess.run(
        [sys.executable, "-m", "payload", "replay", "--max-frames", "3", "--report", str(report)],
        capture_output=True, text=True, cwd=copy, env=clean_env(), timeout=600,
    )  # fmt: skip
    assert replay.returncode == 0, replay.stdout[-2000:] + replay.stderr[-2000:]
    assert Path(json.loads(report.read_text())["summary"]["model"]) == copy / "models" / "landing_unet.tflite"

    suite = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", f"--basetemp={tmp_path / 'tmp'}",
         *BARE_RUN],
        capture_output=True, text=True, cwd=copy, env=clean_env(), timeout=1800,
    )  # fmt: skip
    tail = suite.stdout[-6000:] + suite.stderr[-2000:]
    assert suite.returncode == 0, tail
    skipped = re.findall(r"^SKIPPED \[\d+\] (.*)$", suite.stdout, re.M)
    assert any("../shared/" in s for s in skipped), tail  # the shared tests were there, and skipped


def test_every_test_file_that_names_shared_marks_its_tests():
    """Static, everywhere: a file that spells a ../shared path also uses `pytest.mark.shared`."""
    unmarked = [
        str(p.relative_to(ROOT))
        for p in sorted((ROOT / "tests").rglob("*.py"))
        if p.name not in ("conftest.py", Path(__file__).name)
        and NAMES_SHARED.search(text := p.read_text())
        and "mark.shared" not in text
    ]
    assert unmarked == [], f"these name ../shared without @pytest.mark.shared: {unmarked}"
