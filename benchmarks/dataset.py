"""Data-set generation speed: scene build, image/mask pairs per second, features on 1M points and
their working memory. Run: `.venv/bin/python benchmarks/dataset.py` (add --big for a 10M-point
survey's peak memory)."""

from __future__ import annotations

import argparse
import multiprocessing as mp
import statistics
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tools.dataset import dataset as building
from tools.dataset.dataset import BuildOptions, render_pair
from tools.dataset.features import FeatureOptions, compute_features, neighbour_spacing, sample_surface
from tools.dataset.labels import LabelOptions
from tools.dataset.mesh import grid_faces
from tools.dataset.render import Renderer
from tools.dataset.scene import procedural_scene
from tools.dataset.terrain import TerrainOptions


def timed(fn):
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t0, time.process_time() - c0


def bench_render(pairs: int) -> None:
    scene, wall, _ = timed(lambda: procedural_scene(1, TerrainOptions(), LabelOptions(), FeatureOptions()))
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
    print(
        f"512x512 pair (cast+shade+shadows+augment+PNG), 1 process: median {med_w * 1e3:.0f} ms wall, "
        f"{med_c * 1e3:.0f} ms CPU -> {1 / med_w:.1f} pairs/s wall, {1 / med_c:.1f} pairs/s per core"
    )
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        (out / "images").mkdir()
        (out / "masks").mkdir()
        building._JOB = (renderer, scene, opts, out)  # what build() does per scene, minus the embree build
        with mp.get_context("fork").Pool(2) as pool:
            pool.map(building._render_one, range(4))  # warm the workers
            _, wall, _ = timed(lambda: pool.map(building._render_one, range(pairs), chunksize=2))
        building._JOB = None
    print(f"2 worker processes (build --workers 2), {pairs} pairs to PNG: {pairs / wall:.1f} pairs/s wall")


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
    print(
        f"features on {len(query):,} query points ({len(cloud_v):,} + {len(cloud_s):,} neighbour points): "
        f"{wall:.1f} s wall, {cpu:.1f} s CPU; peak extra memory {peak / 2**20:.0f} MiB "
        f"(of which results {out_bytes / 2**20:.0f} MiB)"
    )


def bench_big_survey(points: int) -> None:
    """A synthetic airborne LAS of `points` points (390 pts/m^2, like lone-star) labelled chunk by
    chunk: peak RSS stays near one chunk's working set plus the raw cloud."""
    import resource

    import laspy

    from tools.dataset.scene import SurveyOptions, SurveySlices

    rng = np.random.default_rng(0)
    side = float(np.sqrt(points / 390.0))
    xy = rng.uniform(0, side, (points, 2))
    z = 0.5 * np.sin(xy[:, 0] / 7.0) + rng.normal(0, 0.02, points)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "big.las"
        header = laspy.LasHeader(point_format=1, version="1.2")
        header.scales = [0.001, 0.001, 0.001]
        las = laspy.LasData(header)
        las.x, las.y, las.z = xy[:, 0], xy[:, 1], z
        las.intensity = rng.integers(100, 2000, points).astype(np.uint16)
        las.write(path)
        del las, xy, z
        rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        t0 = time.perf_counter()
        slices = SurveySlices(path, SurveyOptions(), LabelOptions(), FeatureOptions(), seed=0)
        n = 0
        for scene in slices:
            n += len(scene.points.xyz)
        wall = time.perf_counter() - t0
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(
        f"survey of {points:,} points ({side:.0f} m square, {len(slices)} chunks of 80 m): labelled "
        f"{n:,} points in {wall:.0f} s; peak RSS {rss:.0f} MiB (before loading {rss0:.0f} MiB)"
    )


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--pairs", type=int, default=30, help="image/mask pairs to time")
    p.add_argument("--points", type=int, default=1_000_000, help="query points for the feature benchmark")
    p.add_argument("--big", action="store_true", help="also label a synthetic 10M-point survey (minutes)")
    args = p.parse_args()
    bench_render(args.pairs)
    bench_features(args.points)
    bench_features(args.points // 4)
    if args.big:
        bench_big_survey(10_000_000)
    return 0


if __name__ == "__main__":
    sys.exit(main())
