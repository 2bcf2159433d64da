"""`python -m tools.dataset build`: output layout, index, splits, determinism, CLI behaviour."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from tools.dataset.__main__ import VERBS, main
from tools.dataset.dataset import assign_splits

REPO = Path(__file__).resolve().parents[2]
SMALL = ["--terrain-size", "40", "--terrain-spacing", "0.25", "--width", "64", "--height", "64"]


def build(out: Path, seed: int, count: int = 6, workers: int = 1) -> int:
    args = ["--count", str(count), "--seed", str(seed), "--workers", str(workers), *SMALL]
    return main(["build", "--out", str(out), *args])


def files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ds") / "a"
    assert build(out, seed=5) == 0
    return out


def test_layout_and_index(built: Path) -> None:
    rows = list(csv.DictReader((built / "index.csv").read_text().splitlines()))
    assert len(rows) == 6
    for r in rows:
        image = cv2.imread(str(built / r["image"]), cv2.IMREAD_UNCHANGED)
        mask = cv2.imread(str(built / r["mask"]), cv2.IMREAD_UNCHANGED)
        assert image.shape == mask.shape == (64, 64) and image.dtype == np.uint8
        assert set(np.unique(mask)) <= {0, 255}
        assert float(r["safe_fraction"]) == pytest.approx((mask > 0).mean(), abs=1e-5)
        assert r["split"] in {"train", "test", "representative"}
        assert r["source"] == "procedural:5000" and r["seed"] == "5"
        assert 5.0 <= float(r["height_m"]) <= 45.0 and 0.0 <= float(r["deflection_deg"]) <= 45.0
        rot = np.array([[float(r[f"r{i}{j}"]) for j in range(3)] for i in range(3)])
        np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-5)
        for key in ("fx", "fy", "cx", "cy", "cam_x", "cam_y", "cam_z"):
            assert key in r
    assert (built / "contact_sheet.png").is_file() and (built / "dataset.json").is_file()


def test_a_colour_build_writes_rgb_images_with_the_same_masks_and_poses(tmp_path: Path) -> None:
    """`--colour` (with the camera effects) writes 3-channel PNGs, says so in dataset.json, and draws
    the same views and masks as the gray build of the same seed: only the image's channels differ."""
    opts = ["--count", "3", "--seed", "6", "--workers", "1", "--camera-effects", *SMALL]
    assert main(["build", "--out", str(tmp_path / "g"), *opts]) == 0
    assert main(["build", "--out", str(tmp_path / "c"), *opts, "--colour"]) == 0
    assert json.loads((tmp_path / "c" / "dataset.json").read_text())["channels"] == 3
    assert json.loads((tmp_path / "g" / "dataset.json").read_text())["channels"] == 1
    gray_rows = list(csv.DictReader((tmp_path / "g" / "index.csv").read_text().splitlines()))
    rows = list(csv.DictReader((tmp_path / "c" / "index.csv").read_text().splitlines()))
    assert [r["cam_x"] for r in rows] == [r["cam_x"] for r in gray_rows]
    for r in rows:
        image = cv2.imread(str(tmp_path / "c" / r["image"]), cv2.IMREAD_UNCHANGED)
        assert image.shape == (64, 64, 3)
        assert not np.array_equal(image[..., 0], image[..., 2])  # real colour, not gray thrice
        masks = [cv2.imread(str(tmp_path / d / r["mask"]), cv2.IMREAD_UNCHANGED) for d in ("c", "g")]
        assert np.array_equal(*masks)
    assert cv2.imread(str(tmp_path / "c" / "contact_sheet.png"), cv2.IMREAD_UNCHANGED).ndim == 3


def test_camera_pose_in_index_reprojects_the_target(built: Path) -> None:
    """The stored pose and intrinsics put the aimed-at terrain point at the image centre."""
    for r in csv.DictReader((built / "index.csv").read_text().splitlines()):
        rot = np.array([[float(r[f"r{i}{j}"]) for j in range(3)] for i in range(3)])
        cam = np.array([float(r["cam_x"]), float(r["cam_y"]), float(r["cam_z"])])
        target = np.array([float(r["target_x"]), float(r["target_y"]), float(r["target_z"])])
        p = rot.T @ (target - cam)
        u = float(r["fx"]) * p[0] / p[2] + float(r["cx"])
        v = float(r["fy"]) * p[1] / p[2] + float(r["cy"])
        assert abs(u - 31.5) < 0.01 and abs(v - 31.5) < 0.01


def test_same_seed_same_dataset_other_seed_differs(built: Path, tmp_path: Path) -> None:
    assert build(tmp_path / "b", seed=5, workers=2) == 0  # worker processes do not change the result
    assert files(built) == files(tmp_path / "b")
    assert build(tmp_path / "c", seed=6) == 0
    a, c = files(built), files(tmp_path / "c")
    assert a.keys() == c.keys()
    assert a["images/000000.png"] != c["images/000000.png"]


def test_splits_have_exact_sizes() -> None:
    s = assign_splits(100, 3, 0.15, 0.05)
    assert (s.count("train"), s.count("test"), s.count("representative")) == (80, 15, 5)
    assert s == assign_splits(100, 3, 0.15, 0.05) and s != assign_splits(100, 4, 0.15, 0.05)
    with pytest.raises(ValueError):
        assign_splits(10, 0, 0.8, 0.5)


def test_help_documents_every_option_with_default() -> None:
    for sub in VERBS:
        out = subprocess.run(
            [sys.executable, "-m", "tools.dataset", sub, "--help"],
            cwd=REPO,
            capture_output=True,
            text=True,
            check=True,
        ).stdout
        assert "--seed" in out and "(default:" in out
    out = subprocess.run(
        [sys.executable, "-m", "tools.dataset", "build", "--help"],
        cwd=REPO,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    for opt in ("--count", "--out", "--verticality-max", "--variation-max", "--sigma", "--max-deflection"):
        assert opt in out


def test_bad_input_is_one_line_and_exit_2(tmp_path: Path) -> None:
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "tools.dataset",
            "build",
            str(tmp_path / "none.laz"),
            "--out",
            str(tmp_path / "o"),
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "no such survey file" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_videos_with_an_empty_or_foreign_sites_file_is_one_line(tmp_path: Path, capsys) -> None:
    sites = tmp_path / "sites.csv"
    for text in ("", "hello\n", "name,x,y,z,label,radius,safe_fraction,kind\n"):
        sites.write_text(text)
        assert main(["videos", "--sites", str(sites), "--out", str(tmp_path / "v")]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "lists no sites" in err and str(sites) in err, err
    assert not (tmp_path / "v").exists()


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--dry", "1.5"], "--dry must be a chance between 0 and 1"),
        (["--yards", "-1"], "--yards must be 0 or more"),
        (["--houses", "-1"], "--houses must be 0 or more"),
        (["--rivers", "-2"], "--rivers must be 0 or more"),
        (["--glints", "-0.1"], "--glints must be a share between 0 and 1"),
        (["--colour"], "--colour needs --camera-effects"),
        (["--trails", "2"], "--trails must be a chance between 0 and 1"),
    ],
)
def test_bad_terrain_looks_are_one_line_and_write_nothing(tmp_path: Path, capsys, args, says) -> None:
    assert main(["build", "--out", str(tmp_path / "o"), "--count", "2", *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and says in err, err
    assert not (tmp_path / "o").exists()
