"""The wheel a user installs: it carries the model, its metadata and the sample, and replays from /tmp.

`python -m build` makes the sdist and then the wheel from that sdist, so a wheel that holds
everything also shows that the sdist does. The build runs offline (`--no-isolation`: setuptools
and build come from the dev extra) on a copy of the checkout, so the tree is not written to.
The installed wheel runs with `pip install --no-deps --target` (the dependencies are the test
environment's own), from a directory outside the checkout, with no `PAYLOAD_MODELS`.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tarfile
import zipfile
from pathlib import Path

import pytest

import payload

ROOT = Path(__file__).resolve().parents[1]
MODELS = sorted(p.name for p in (ROOT / "models").iterdir() if p.is_file())
SAMPLE = ("sample.mp4", "sample.json")
NOT_COPIED = shutil.ignore_patterns(
    ".git", ".venv", "build", "dist", "out", "*.egg-info", "__pycache__", ".pytest_cache", ".hypothesis",
    ".ruff_cache", "tests", "benchmarks", "tools",
)  # fmt: skip


@pytest.fixture(scope="module")
def dist(tmp_path_factory) -> dict[str, Path]:
    """{"wheel": ..., "sdist": ...} built from a copy of this checkout."""
    pytest.importorskip("build", reason="the dev extra's `build` is not installed")
    work = tmp_path_factory.mktemp("dist")
    src = work / "src"
    shutil.copytree(ROOT, src, ignore=NOT_COPIED)
    out = work / "out"
    r = subprocess.run(
        [sys.executable, "-m", "build", "--no-isolation", "--outdir", str(out), str(src)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    (wheel,) = out.glob("payload-*.whl")
    (sdist,) = out.glob("payload-*.tar.gz")
    return {"wheel": wheel, "sdist": sdist}


def test_wheel_carries_the_models_folder_the_sample_and_the_version(dist) -> None:
    assert "landing_unet.tflite" in MODELS and "landing_unet.json" in MODELS
    with zipfile.ZipFile(dist["wheel"]) as whl:
        names = set(whl.namelist())
        for name in MODELS:  # whatever models/ holds at build time, byte for byte
            assert whl.read(f"payload/models/{name}") == (ROOT / "models" / name).read_bytes(), name
        for name in SAMPLE:
            assert whl.read(f"payload/data/{name}") == (ROOT / "payload" / "data" / name).read_bytes()
        meta = whl.read(f"payload-{payload.__version__}.dist-info/METADATA").decode()
        entry = whl.read(f"payload-{payload.__version__}.dist-info/entry_points.txt").decode()
    assert f"\nVersion: {payload.__version__}\n" in meta
    assert "payload = payload.cli:main" in entry
    assert "payload/paths.py" in names and "payload/model/backends.py" in names
    top = {n.split("/")[0] for n in names}
    assert top == {"payload", f"payload-{payload.__version__}.dist-info"}  # no stray top-level models/


def test_sdist_carries_the_models_folder_and_the_packaging_hook(dist) -> None:
    with tarfile.open(dist["sdist"]) as tar:
        names = {n.split("/", 1)[1] for n in tar.getnames() if "/" in n}
    assert {f"models/{n}" for n in MODELS} <= names
    assert {"setup.py", "pyproject.toml", "payload/data/sample.mp4"} <= names


def test_installed_wheel_replays_the_bundled_sample_from_another_directory(dist, tmp_path) -> None:
    target = tmp_path / "site"
    r = subprocess.run(
        [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-compile", "--target", str(target),
         str(dist["wheel"])],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    env = {k: v for k, v in os.environ.items() if k != "PAYLOAD_MODELS"}
    env["PYTHONPATH"] = str(target)  # ahead of the checkout (and its editable install)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()

    version = subprocess.run(
        [sys.executable, str(target / "bin" / "payload"), "--version"],
        capture_output=True, text=True, cwd=elsewhere, env=env, timeout=60,
    )  # fmt: skip
    assert version.returncode == 0 and version.stdout.strip() == f"payload {payload.__version__}"

    report = tmp_path / "report.json"
    r = subprocess.run(
        [sys.executable, "-m", "payload", "replay", "--max-frames", "3", "--report", str(report)],
        capture_output=True, text=True, cwd=elsewhere, env=env, timeout=300,
    )  # fmt: skip
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    s = json.loads(report.read_text())["summary"]
    assert Path(s["model"]) == target / "payload" / "models" / "landing_unet.tflite"
    assert s["frames"] == 3 and s["verdict"] in ("safe", "unsafe")
    assert str(target / "payload" / "data" / "sample.mp4") in r.stdout


def test_models_are_found_in_the_package_then_the_checkout_and_payload_models_wins(
    tmp_path, monkeypatch
) -> None:
    from payload import paths

    monkeypatch.delenv(paths.MODELS_ENV, raising=False)
    pkg = tmp_path / "site" / "payload"
    (pkg / "models").mkdir(parents=True)
    monkeypatch.setattr(paths, "PACKAGE_DIR", pkg)
    assert paths.models_dir() == pkg / "models"  # nothing anywhere: the wheel's place, for the error
    (tmp_path / "site" / "models").mkdir()
    (tmp_path / "site" / "models" / paths.DEFAULT_MODEL_NAME).write_bytes(b"x")
    assert paths.models_dir() == pkg / "models"  # a foreign site-packages/models/ is not ours
    (tmp_path / "site" / "pyproject.toml").write_text("")
    assert paths.models_dir() == tmp_path / "site" / "models"  # a checkout's models/
    (pkg / "models" / paths.DEFAULT_MODEL_NAME).write_bytes(b"x")
    assert paths.default_model() == pkg / "models" / paths.DEFAULT_MODEL_NAME  # installed wins
    monkeypatch.setenv(paths.MODELS_ENV, str(tmp_path / "mine"))
    assert paths.default_model() == tmp_path / "mine" / paths.DEFAULT_MODEL_NAME


def test_version_flag(capsys) -> None:
    from payload import cli

    with pytest.raises(SystemExit) as exc:
        cli.main(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out.strip() == f"payload {payload.__version__}"
