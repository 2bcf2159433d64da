"""Real ground texture on the procedural terrain (`build --real-textures`): patches come only from
the safe ground of train images, carry local contrast but no brightness, tile without seams, and
change only the ground materials of a render, never its labels."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from tools.dataset.__main__ import main
from tools.dataset.camera import CameraOptions, camera_from_target
from tools.dataset.ortho import load_labels
from tools.dataset.render import Lighting, Renderer
from tools.dataset.sampling import bilinear
from tools.dataset.terrain import MATERIAL_IDS
from tools.dataset.texture_bank import (
    GROUND_MATERIALS,
    choose_for_materials,
    cut_textures,
    local_contrast,
    make_periodic,
)

SAFE_BOX = (30, 20, 330, 260)  # x0, y0, x1, y1 of the safe rectangle, pixels


def write_label(tmp: Path, split: str = "train", name: str = "scene-a") -> Path:
    """A 400 x 300 photo: stripes inside a safe rectangle, a bright flat unsafe frame around it."""
    img = np.full((300, 400, 3), 230, dtype=np.uint8)
    x0, y0, x1, y1 = SAFE_BOX
    stripes = (100 + 40 * np.sin(np.arange(x1 - x0) / 3.0)).astype(np.uint8)
    img[y0:y1, x0:x1] = stripes[None, :, None]
    cv2.imwrite(str(tmp / f"{name}.png"), img)
    label = {
        "scene": name,
        "image": f"{name}.png",
        "gsd_m": 0.05,
        "split": split,
        "default": "unsafe",
        "regions": [{"class": "safe", "reason": "box", "polygon": [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]}],
    }
    path = tmp / f"{name}.json"
    path.write_text(json.dumps(label))
    return path


def test_patches_lie_inside_the_safe_ground_of_train_images(tmp_path: Path) -> None:
    bank = cut_textures([load_labels(write_label(tmp_path), tmp_path)], np.random.default_rng(0), per_image=5)
    assert len(bank) == 5
    for tex in bank:
        r0, c0 = (int(v) for v in tex.source.split("@")[1].split(","))
        n = tex.detail.shape[0]
        x0, y0, x1, y1 = SAFE_BOX
        assert x0 <= c0 and c0 + n <= x1 and y0 <= r0 and r0 + n <= y1, tex.source  # never the frame
        assert tex.metres_per_texel == 0.05 and tex.period_m == pytest.approx(n * 0.05)
        assert abs(float(tex.detail.mean())) < 0.05 and tex.detail.std() > 0.1  # stripes, no brightness
    with pytest.raises(ValueError, match="a validation image; real textures come from train images only"):
        cut_textures(
            [load_labels(write_label(tmp_path, "validation", "scene-v"), tmp_path)], np.random.default_rng(0)
        )


def test_local_contrast_ignores_brightness() -> None:
    rng = np.random.default_rng(2)
    g = cv2.GaussianBlur(rng.random((64, 64)).astype(np.float32), (0, 0), 2) * 0.4 + 0.2
    np.testing.assert_allclose(local_contrast(g, 8.0), local_contrast(1.5 * g, 8.0), atol=0.01)
    assert np.abs(local_contrast(np.full((32, 32), 0.4, np.float32), 4.0)).max() < 1e-6


def test_a_periodic_patch_has_no_seam_and_keeps_its_contrast() -> None:
    rng = np.random.default_rng(3)
    n = 96
    ramp = np.tile(np.linspace(-0.5, 0.5, n, dtype=np.float32), (n, 1))  # a hard seam when tiled as is
    noise = cv2.GaussianBlur(rng.standard_normal((n, n)).astype(np.float32), (0, 0), 1.5)
    patch = ramp + noise

    def seam_vs_inside(t: np.ndarray) -> float:
        inside = np.abs(np.diff(t, axis=1)).mean()
        return float(np.abs(t[:, -1] - t[:, 0]).mean() / inside)

    assert seam_vs_inside(patch) > 5.0
    periodic = make_periodic(patch)
    assert seam_vs_inside(periodic) < 2.0 and seam_vs_inside(periodic.T) < 2.0
    assert 0.8 < make_periodic(noise).std() / noise.std() < 1.2
    # sampling wraps: one period further is the same value
    u, v = rng.uniform(0, n, 50), rng.uniform(0, n, 50)
    again = bilinear(periodic, u + n, v - n, wrap=True)
    np.testing.assert_allclose(bilinear(periodic, u, v, wrap=True), again, atol=1e-5)


def test_real_textures_change_the_ground_not_the_labels(small_scene, tmp_path: Path) -> None:
    bank = cut_textures([load_labels(write_label(tmp_path), tmp_path)], np.random.default_rng(0))
    ground = choose_for_materials(bank, (0, 0), MATERIAL_IDS)
    assert set(ground) == {MATERIAL_IDS[m] for m in GROUND_MATERIALS}
    assert choose_for_materials(bank, (0, 0), MATERIAL_IDS).keys() == ground.keys()
    opts = CameraOptions(width=96, height=96)
    x0, y0, x1, y1 = small_scene.aim_bounds
    target = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    target[2] = Renderer(small_scene.mesh).surface_at(target[None, :2])[0][0]
    cam = camera_from_target(target, 20.0, 0.0, 0.3, 0.0, opts)
    light = Lighting(shadows=False)
    plain = Renderer(small_scene.mesh, texture_seed=1).render(cam, light)
    real = Renderer(small_scene.mesh, texture_seed=1, ground=ground).render(cam, light)
    np.testing.assert_array_equal(plain.safety, real.safety)
    np.testing.assert_array_equal(plain.hit, real.hit)
    changed = np.abs(plain.gray() - real.gray()) > 1e-3
    assert changed.mean() > 0.3  # the ground wears the stripes
    assert abs(float(real.gray().mean() / plain.gray().mean()) - 1.0) < 0.1  # the colours stay


def test_bad_texture_sources_are_one_line_and_write_nothing(tmp_path: Path, capsys) -> None:
    val = write_label(tmp_path, "validation", "scene-v")
    cases = ((val, "real textures come from train images only"), (tmp_path / "no.json", "no such"))
    for given, says in cases:
        out = tmp_path / "o"
        args = ["build", "--out", str(out), "--count", "2", "--real-textures", str(given)]
        assert main([*args, "--texture-root", str(tmp_path)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and says in err, err
        assert not out.exists()
