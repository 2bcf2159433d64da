"""Real imagery as scenes: label files, the draped-plane renderer against direct projection, the
training builder's balance and the validation flights' manifest — all on images made here, plus a
check of the committed hand labels (their image files only where ../shared is present)."""

from __future__ import annotations

import csv
import json
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from tools.dataset.__main__ import main as dataset_main
from tools.dataset.augment import CameraEffects, camera_effects, random_gray
from tools.dataset.camera import Camera, intrinsics, look_at
from tools.dataset.ortho import LabelError, OrthoScene, Region, label_raster, load_labels
from tools.dataset.ortho_data import OrthoBuildOptions, ValidationOptions, build_ortho, render_validation
from tools.dataset.videos import FlightOptions

REPO = Path(__file__).resolve().parents[2]
COMMITTED = REPO / "tools" / "realdata" / "labels"
REAL = REPO / "../shared/data/real"


def _write_scene(tmp: Path, split: str = "train", sites: list | None = None) -> Path:
    """A 400x300 textured image (gsd 0.05 m) whose left half is labelled safe, with a red marker."""
    rng = np.random.default_rng(1)
    img = (rng.random((300, 400, 3)) * 120 + 60).astype(np.uint8)
    img[150:154, 300:304] = (0, 0, 255)  # BGR red marker at columns 300-303, rows 150-153
    cv2.imwrite(str(tmp / "img.png"), img)
    label = {
        "scene": "synthetic",
        "image": "img.png",
        "gsd_m": 0.05,
        "split": split,
        "default": "unsafe",
        "regions": [
            {"class": "safe", "reason": "left half", "polygon": [[0, 0], [200, 0], [200, 300], [0, 300]]},
            {"class": "unsafe", "reason": "a bush", "polygon": [[50, 50], [70, 50], [70, 70], [50, 70]]},
        ],
        "sites": sites or [],
    }
    path = tmp / "synthetic.json"
    path.write_text(json.dumps(label))
    return path


def test_label_raster_paints_unsafe_over_safe_and_defaults_to_unsafe() -> None:
    regions = (
        Region("safe", "", np.array([[0, 0], [10, 0], [10, 10], [0, 10]], float)),
        Region("unsafe", "", np.array([[2, 2], [5, 2], [5, 5], [2, 5]], float)),
    )
    mask = label_raster(regions, (20, 20))
    assert mask[8, 8] == 255 and mask[3, 3] == 0 and mask[15, 15] == 0


def test_overlapping_polygons_of_one_class_stay_that_class() -> None:
    """Two overlapping unsafe squares on a safe field (a tree and its shadow): their overlap is
    unsafe, and two overlapping safe squares leave no unsafe hole (OpenCV's fill of several contours
    at once goes by parity and would get both wrong)."""

    def square(x0, y0, x1, y1):
        return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], float)

    regions = (
        Region("safe", "", square(0, 0, 12, 20)),
        Region("safe", "", square(8, 0, 20, 20)),
        Region("unsafe", "", square(2, 2, 8, 8)),
        Region("unsafe", "", square(5, 5, 11, 11)),
    )
    mask = label_raster(regions, (20, 20))
    assert mask[6, 6] == 0  # in both unsafe squares
    assert mask[3, 3] == 0 and mask[10, 10] == 0  # in one each
    assert (
        mask[15, 10] == 255 and mask[15, 2] == 255 and mask[15, 18] == 255
    )  # the safe overlap and each side


def test_bad_label_files_give_one_line_errors(tmp_path: Path) -> None:
    path = _write_scene(tmp_path)
    raw = json.loads(path.read_text())
    for change, word in (
        ({"split": "test"}, "split"),
        ({"gsd_m": 0}, "gsd"),
        ({"image": "nope.png"}, "not found"),
    ):
        bad = tmp_path / "bad.json"
        bad.write_text(json.dumps({**raw, **change}))
        with pytest.raises(LabelError, match=word):
            load_labels(bad, tmp_path)
    assert (
        dataset_main(
            ["ortho", str(tmp_path / "bad.json"), "--data-root", str(tmp_path), "--out", str(tmp_path / "o")]
        )
        == 2
    )


def test_draped_view_matches_direct_projection(tmp_path: Path) -> None:
    """The marker's world position, projected by the pinhole model directly, is where the
    homography-warped view shows it (for a tilted, rolled camera)."""
    scene = OrthoScene(load_labels(_write_scene(tmp_path), tmp_path))
    marker = scene.pixel_to_world(np.array([[301.5, 151.5]]))[0]
    target = np.array([marker[0] - 1.0, marker[1] + 0.5, 0.0])
    fx, fy, cx, cy = intrinsics(320, 240, 60.0)
    pos = target + np.array([2.0, -1.0, 6.0])
    cam = Camera(320, 240, fx, fy, cx, cy, pos, look_at(pos, target, roll=0.4))
    view = scene.render(cam)
    red = (view.color[..., 0] > 0.9) & (view.color[..., 1] < 0.2)
    rows, cols = np.nonzero(red)
    uv, depth = cam.project(np.array([[marker[0], marker[1], 0.0]]))
    assert depth[0] > 0 and len(rows) > 0
    assert abs(cols.mean() - uv[0, 0]) < 1.5 and abs(rows.mean() - uv[0, 1]) < 1.5
    # the label follows the image: the view's safe pixels are those left of image column 200
    z, safety = scene.surface_at(scene.pixel_to_world(np.array([[100.0, 100.0], [300.0, 100.0]])))
    assert list(safety) == [1.0, 0.0] and np.all(z == 0)


def test_views_beyond_the_edges_are_mirrored_or_unsafe(tmp_path: Path) -> None:
    labels = load_labels(_write_scene(tmp_path), tmp_path)
    scene = OrthoScene(labels, mirror=False)
    fx, fy, cx, cy = intrinsics(64, 64, 60.0)
    pos = np.array([-50.0, 50.0, 10.0])  # far outside the image, looking down
    cam = Camera(64, 64, fx, fy, cx, cy, pos, look_at(pos, pos - [0, 0, 1]))
    view = scene.render(cam)
    assert not view.hit.any() and (view.mask() == 0).all()
    # mirrored: just beyond the left edge the view shows the safe left half's mirror image
    mirrored = OrthoScene(labels, mirror=True)
    pos = np.array([-3.0, -7.5, 4.0])
    cam = Camera(64, 64, fx, fy, cx, cy, pos, look_at(pos, pos - [0, 0, 1]))
    view = mirrored.render(cam)
    assert view.hit.all() and mirrored.last_mirrored > 0.9
    assert (view.mask() == 255).mean() > 0.5


def test_training_build_balances_aims_and_writes_the_build_layout(tmp_path: Path) -> None:
    labels = load_labels(_write_scene(tmp_path), tmp_path)
    opts = OrthoBuildOptions(count=12, seed=3, size=64, max_gsd_m=0.08, test_fraction=0.25)
    rows = build_ortho(tmp_path / "out", [labels], opts)
    assert len(rows) == 12
    assert 3 <= sum(r["aim"] == "safe" for r in rows) <= 9
    assert {r["split"] for r in rows} >= {"train", "test"}
    for r in rows:
        img = cv2.imread(str(tmp_path / "out" / r["image"]), cv2.IMREAD_UNCHANGED)
        mask = cv2.imread(str(tmp_path / "out" / r["mask"]), cv2.IMREAD_UNCHANGED)
        assert img.shape == mask.shape == (64, 64) and set(np.unique(mask)) <= {0, 255}
    again = build_ortho(tmp_path / "again", [labels], opts)
    a = cv2.imread(str(tmp_path / "out" / rows[5]["image"]))
    b = cv2.imread(str(tmp_path / "again" / again[5]["image"]))
    assert np.array_equal(a, b)  # same seed, same data


def test_aim_at_words_aims_into_the_regions_whose_reason_names_them(tmp_path: Path, capsys) -> None:
    """`--aim-at bush`: that share of the views is centred inside the bush polygon (pixels 50-70),
    the rest keep the safe/unsafe balance; a label file with no such region is a one-line error."""
    labels = load_labels(_write_scene(tmp_path), tmp_path)
    base = OrthoBuildOptions(count=8, seed=3, size=64, max_gsd_m=0.08)
    always = replace(base, aim_words=("BUSH",), aim_words_share=1.0)
    rows = build_ortho(tmp_path / "all", [labels], always)
    assert [r["aim"] for r in rows] == ["focus"] * 8
    for r in rows:  # the aim point, back in image pixels (x = col * gsd, y = -row * gsd)
        col, row = r["target_x"] / 0.05, -r["target_y"] / 0.05
        assert 50 <= col <= 70 and 50 <= row <= 70, (col, row)
    half = build_ortho(tmp_path / "half", [labels], replace(always, count=40, aim_words_share=0.5))
    aims = [r["aim"] for r in half]
    assert 8 <= aims.count("focus") <= 32 and aims.count("safe") >= 4
    with pytest.raises(ValueError, match="names any of: roof"):
        build_ortho(tmp_path / "none", [labels], replace(always, aim_words=("roof",)))
    label = str(tmp_path / "synthetic.json")
    argv = ["ortho", label, "--data-root", str(tmp_path), "--out", str(tmp_path / "cli")]
    assert dataset_main([*argv, "--aim-at", "roof"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "synthetic.json" in err and "roof" in err
    assert dataset_main([*argv, "--aim-at", "bush", "--aim-at-share", "1.5"]) == 2
    assert "--aim-at-share" in capsys.readouterr().err


def test_validation_flights_take_their_truth_from_the_sites(tmp_path: Path) -> None:
    sites = [
        {"name": "left", "x": 120, "y": 150, "truth": "safe", "case": "plain", "why": "labelled safe"},
        {"name": "right", "x": 300, "y": 150, "truth": "unsafe", "case": "plain", "why": "unlabelled"},
    ]
    labels = load_labels(_write_scene(tmp_path, "validation", sites), tmp_path)
    opts = ValidationOptions(
        flight=FlightOptions(seconds=0.4, fps=5.0, width=96, height=72), site_radius_m=0.5
    )
    manifest = render_validation(tmp_path / "val", [labels], opts)
    rows = list(csv.DictReader(manifest.open()))
    assert [r["label"] for r in rows] == ["safe", "unsafe"]
    site_rows = list(csv.DictReader((tmp_path / "val" / "sites.csv").open()))
    assert float(site_rows[0]["label_disc_safe"]) == 1.0 and float(site_rows[1]["label_disc_safe"]) == 0.0
    cap = cv2.VideoCapture(str(tmp_path / "val" / rows[0]["video"]))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 2


def test_camera_effects_stay_in_range_and_are_seeded() -> None:
    rgb = np.random.default_rng(0).random((64, 64, 3)).astype(np.float32)
    opts = CameraEffects()
    outs = []
    for _ in range(2):
        rng = np.random.default_rng(5)
        outs.append(camera_effects(random_gray(rgb, rng, opts), rng, opts))
    assert np.array_equal(outs[0], outs[1])
    assert outs[0].dtype == np.float32 and outs[0].min() >= 0.0 and outs[0].max() <= 1.0


def _committed() -> list[dict]:
    return [json.loads(p.read_text()) | {"_file": p.name} for p in sorted(COMMITTED.glob("*.json"))]


def test_committed_labels_are_well_formed_and_split_by_scene() -> None:
    labels = _committed()
    assert labels, "no hand labels committed under tools/realdata/labels"
    by_split: dict[str, set[str]] = {"train": set(), "validation": set()}
    for lab in labels:
        assert lab["split"] in by_split, lab["_file"]
        by_split[lab["split"]].add(lab["image"])
        for reg in lab["regions"]:
            assert reg["class"] in ("safe", "unsafe") and reg["reason"].strip(), lab["_file"]
        assert (lab["split"] == "validation") == bool(lab.get("sites")), lab["_file"]
    assert not by_split["train"] & by_split["validation"], "an image is in both splits"
    sites = [s for lab in labels for s in lab.get("sites", [])]
    safe = sum(s["truth"] == "safe" for s in sites)
    assert len(sites) >= 18 and 0.35 <= safe / len(sites) <= 0.65


@pytest.mark.shared("data/real")
def test_committed_labels_load_with_their_images() -> None:
    for path in sorted(COMMITTED.glob("*.json")):
        lab = load_labels(path, REAL)
        h, w = cv2.imread(str(lab.image)).shape[:2]
        for reg in lab.regions:
            assert reg.polygon[:, 0].min() >= -1 and reg.polygon[:, 0].max() <= w + 1, path.name
            assert reg.polygon[:, 1].min() >= -1 and reg.polygon[:, 1].max() <= h + 1, path.name
        for s in lab.sites:
            assert 0 <= s.x < w and 0 <= s.y < h, (path.name, s.name)


def test_a_draw_without_a_usable_view_is_drawn_again_not_fatal(tmp_path: Path, monkeypatch) -> None:
    """One unlucky draw (no view avoids the no-data) must not stop a long build: that pair is drawn
    again with a fresh seed; a scene that never yields a view still fails with its error."""
    import tools.dataset.ortho_data as od

    labels = load_labels(_write_scene(tmp_path), tmp_path)
    opts = OrthoBuildOptions(count=4, seed=3, size=64, max_gsd_m=0.08, test_fraction=0.25)
    real = od.render_ortho_pair
    seen: list[int] = []

    def flaky(scene, rng, o, focus=None):
        seen.append(1)
        if len(seen) == 2:  # the second pair's first draw
            raise ValueError("synthetic: no camera view avoids the no-data areas")
        return real(scene, rng, o, focus)

    monkeypatch.setattr(od, "render_ortho_pair", flaky)
    rows = build_ortho(tmp_path / "out", [labels], opts)
    assert len(rows) == 4 and len(seen) == 5

    def never(scene, rng, o, focus=None):
        raise ValueError("synthetic: no camera view avoids the no-data areas")

    monkeypatch.setattr(od, "render_ortho_pair", never)
    with pytest.raises(ValueError, match="no camera view"):
        build_ortho(tmp_path / "never", [labels], opts)


def test_mark_default_tells_the_file_default_from_the_drawn_polygons() -> None:
    """Golden: an unsafe pixel that sees imagery outside every polygon becomes 64; a drawn unsafe one,
    one seeing no imagery, and a safe one keep their value."""
    from tools.dataset.ortho_data import mark_default

    mask = np.array([[0, 255, 0, 0]], np.uint8)
    hit = np.array([[True, True, True, False]])
    drawn = np.array([[False, False, True, False]])
    np.testing.assert_array_equal(mark_default(mask, hit, drawn), [[64, 255, 0, 0]])


def test_marked_build_is_the_plain_build_with_the_default_marked(tmp_path: Path) -> None:
    """`--mark-default`: the same images, the masks equal once 64 is read as 0, 64 where the views
    see the undrawn right half, and the drawn bush (aimed at) stays 0 at the view's centre."""
    labels = load_labels(_write_scene(tmp_path), tmp_path)
    opts = OrthoBuildOptions(count=10, seed=4, size=64, max_gsd_m=0.08)
    plain = build_ortho(tmp_path / "plain", [labels], opts)
    marked = build_ortho(tmp_path / "marked", [labels], replace(opts, mark_default=True))
    seen_default = 0
    for a, b in zip(plain, marked, strict=True):
        img_a, img_b = (
            cv2.imread(str(tmp_path / d / r["image"]), 0) for d, r in (("plain", a), ("marked", b))
        )
        m_a, m_b = (cv2.imread(str(tmp_path / d / r["mask"]), 0) for d, r in (("plain", a), ("marked", b)))
        assert np.array_equal(img_a, img_b) and set(np.unique(m_b)) <= {0, 64, 255}
        assert np.array_equal(m_a, np.where(m_b == 64, 0, m_b))
        seen_default += int((m_b == 64).any())
        assert b["default_fraction"] == pytest.approx(float((m_b == 64).mean()))
    assert seen_default >= 3
    bush = build_ortho(
        tmp_path / "bush",
        [labels],
        replace(opts, count=4, mark_default=True, aim_words=("bush",), aim_words_share=1.0),
    )
    for r in bush:
        assert cv2.imread(str(tmp_path / "bush" / r["mask"]), 0)[32, 32] == 0
