"""Data-set generation speed: scene build, image/mask pairs per second, features on 1M points and
their working memory. Run: `.venv/bin/python benchmarks/dataset.py` (add --big for 10M points)."""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tools.dataset.dataset import BuildOptions, build, render_pair  # noqa: E402
from tools.dataset.features import FeatureOptions, compute_features, neighbour_spacing, sample_surface  # noqa: E402
from tools.dataset.labels import LabelOptions  # noqa: E402
from tools.dataset.mesh import grid_faces  # noqa: E402
from tools.dataset.render import Renderer  # noqa: E402
from tools.dataset.scene import procedural_scene  # noqa: E402
from tools.dataset.terrain import TerrainOptions  # noqa: E402


def timed(fn):
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t0, time.process_time() - c0


def bench_render(pairs: int) -> None:
    scene, wall, cpu = timed(lambda: procedural_scene(1, TerrainOptions(), LabelOptions(), FeatureOptions()))
    print(f"procedural scene (128 m, {len(scene.mesh.faces):,} triangles) terrain+labels: {wall:.1f} s wall")
    renderer, wall, _ = timed(lambda: Renderer(scene.mesh))
    print(f"embree scene build: {wall:.1f} s")
    opts = BuildOptions()
    walls, cpus = [], []
    for i in range(pairs):
        def one(i=i):
            image, mask, _ = render_pair(renderer, scene, np.random.default_rng([0, i]), opts)
            cv2.imencode(".png", image)
            cv2.imencode(".png", mask)
        _, w, c = timed(one)
        walls.append(w)
        cpus.append(c)
    med_w, med_c = statistics.median(walls), statistics.median(cpus)
    print(f"512x512 pair (cast+shade+shadows+augment+PNG), 1 process: median {med_w * 1e3:.0f} ms wall, "
          f"{med_c * 1e3:.0f} ms CPU -> {1 / med_w:.1f} pairs/s wall, {1 / med_c:.1f} pairs/s per core")  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        _, wall, _ = timed(lambda: build(Path(tmp), [(scene, pairs)], BuildOptions(count=pairs), workers=2))
    print(f"build() with 2 worker processes, {pairs} pairs on the warm scene: {pairs / wall:.1f} pairs/s wall")


def rough_terrain(side: float, spacing: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    n = round(side / spacing) + 1
    g = np.mgrid[0:n, 0:n].reshape(2, -1).T[:, ::-1] * spacing
    z = 0.5 * np.sin(g[:, 0] / 7.0) + 0.3 * np.cos(g[:, 1] / 5.0) + rng.normal(0, 0.02, len(g))
    return np.column_stack([g, z]), grid_faces(n, n)


def bench_features(points: int) -> None:
    rng = np.random.default_rng(0)
    side = float(np.sqrt(points) * 0.1)
    verts, faces = rough_terrain(side, 0.1, rng)
    sv, ss = neighbour_spacing(FeatureOptions())
    query, _ = sample_surface(verts, faces, side / np.sqrt(points), rng)
    cloud_v, _ = sample_surface(verts, faces, sv, rng)
    cloud_s, _ = sample_surface(verts, faces, ss, rng)
    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    _, wall, cpu = timed(lambda: compute_features(query, cloud_v, cloud_s))
    peak = tracemalloc.get_traced_memory()[1] - base
    tracemalloc.stop()
    out_bytes = len(query) * 8 * (3 + 1 + 1)
    print(f"features on {len(query):,} query points ({len(cloud_v):,} + {len(cloud_s):,} neighbour points): "
          f"{wall:.1f} s wall, {cpu:.1f} s CPU; peak extra memory {peak / 2**20:.0f} MiB "
          f"(of which results {out_bytes / 2**20:.0f} MiB)")  # fmt: skip


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--pairs", type=int, default=30, help="image/mask pairs to time")
    p.add_argument("--points", type=int, default=1_000_000, help="query points for the feature benchmark")
    p.add_argument("--big", action="store_true", help="also run features on 10M points (minutes)")
    args = p.parse_args()
    bench_render(args.pairs)
    bench_features(args.points)
    bench_features(args.points // 4)
    if args.big:
        bench_features(10_000_000)
    return 0


if __name__ == "__main__":
    sys.exit(main())
