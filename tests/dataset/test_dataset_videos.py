"""Validation flights: the site stays at the image centre, MP4 + manifest, site picking, sample."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import cv2
import numpy as np

from tools.dataset.render import Renderer
from tools.dataset.videos import (
    FlightOptions,
    flight_cameras,
    pick_sites,
    read_sites,
    render_sample,
    render_videos,
    write_sites,
)

TINY = FlightOptions(seconds=1.0, fps=5.0, width=96, height=72)


def test_pick_sites_safe_and_unsafe(small_scene, tmp_path: Path) -> None:
    sites = pick_sites(small_scene, 2, 1.0, seed=0)
    assert [s.label for s in sites].count("safe") == 2 and [s.label for s in sites].count("unsafe") == 2
    renderer = Renderer(small_scene.mesh)
    _, safety = renderer.surface_at(np.array([[s.x, s.y] for s in sites]))
    for s, level in zip(sites, safety, strict=True):
        assert (level > 0.5) == (s.label == "safe")
    write_sites(tmp_path / "s.csv", sites)
    assert read_sites(tmp_path / "s.csv") == sites


def test_flight_holds_the_site_at_the_centre(small_scene) -> None:
    site = pick_sites(small_scene, 1, 1.0, seed=1)[0]
    renderer = Renderer(small_scene.mesh)
    cams = flight_cameras(site, FlightOptions(), np.random.default_rng(0), renderer)
    assert len(cams) == 100
    for cam in cams:
        uv, _ = cam.project(np.array([[site.x, site.y, site.z]]))
        np.testing.assert_allclose(uv[0], [cam.cx, cam.cy], atol=1e-6)
        offset = cam.position - [site.x, site.y, site.z]
        tilt = np.degrees(np.arcsin(offset[2] / np.linalg.norm(offset)))
        assert 44.9 <= tilt <= 90.0
        assert 4.99 <= np.linalg.norm(offset) <= 20.01


def test_render_videos_writes_mp4s_and_manifest(small_scene, tmp_path: Path) -> None:
    sites = pick_sites(small_scene, 1, 1.0, seed=2)
    manifest = render_videos(small_scene, sites, tmp_path, TINY, seed=0)
    rows = list(csv.DictReader(manifest.read_text().splitlines()))
    assert [r["label"] for r in rows] == ["safe", "unsafe"]
    for r in rows:
        cap = cv2.VideoCapture(str(tmp_path / r["video"]))
        frames = 0
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            assert frame.shape == (72, 96, 3)
            frames += 1
        assert frames == 5
        assert int(r["square"]) >= 4


def test_sample_flight_has_truth_per_frame(small_scene, tmp_path: Path) -> None:
    info = render_sample(small_scene, tmp_path / "s.mp4", TINY, altitude=12.0, square=16, command="x", seed=0)
    meta = json.loads((tmp_path / "s.json").read_text())
    assert meta == info
    assert len(meta["central_square_safe_fraction"]) == 5
    assert {"fx", "fy", "cx", "cy", "made_with"} <= meta.keys()
    assert (tmp_path / "s.mp4").stat().st_size > 1000
