"""Structured 8-bit grayscale test images (not noise) for representative data sets and fixtures.

Fixture models are converted from random-but-seeded weights; their representative data set must
still look like aerial imagery (smooth shading, flat patches with edges, fine texture) so that the
calibrated activation ranges are realistic rather than fitted to white noise.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _smooth_field(rng: np.random.Generator, h: int, w: int, waves: int) -> np.ndarray:
    """A sum of random low-frequency plane waves in [-1, 1]."""
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    field = np.zeros((h, w), np.float32)
    for _ in range(waves):
        fy, fx = rng.uniform(-3.0, 3.0, 2) / max(h, w)
        phase = rng.uniform(0, 2 * np.pi)
        field += np.cos(2 * np.pi * (fy * yy + fx * xx) * rng.uniform(0.5, 2.0) + phase)
    return field / max(waves, 1)


def structured_image(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    """One uint8 [height, width] image: shaded ground, a few flat blocks and discs, grain."""
    img = 110.0 + 60.0 * _smooth_field(rng, height, width, waves=4)
    yy, xx = np.mgrid[0:height, 0:width]
    for _ in range(rng.integers(2, 7)):
        level = rng.uniform(20, 235)
        if rng.random() < 0.5:
            y0, x0 = rng.integers(0, height), rng.integers(0, width)
            bh, bw = (
                rng.integers(height // 16 + 1, height // 3 + 2),
                rng.integers(width // 16 + 1, width // 3 + 2),
            )
            img[y0 : y0 + bh, x0 : x0 + bw] = level
        else:
            cy, cx = rng.uniform(0, height), rng.uniform(0, width)
            r = rng.uniform(min(height, width) / 20, min(height, width) / 5)
            img[(yy - cy) ** 2 + (xx - cx) ** 2 < r * r] = level
    img += rng.normal(0.0, rng.uniform(2.0, 12.0), (height, width))
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def structured_images(count: int, height: int, width: int, seed: int) -> list[np.ndarray]:
    """`count` reproducible structured images."""
    rng = np.random.default_rng(seed)
    return [structured_image(rng, height, width) for _ in range(count)]


def toy_mask(image: np.ndarray) -> np.ndarray:
    """uint8 mask (255 safe, 0 unsafe): safe where the image is locally flat (small gradient)."""
    import cv2

    f = cv2.GaussianBlur(image.astype(np.float32), (0, 0), 1.5)
    gy, gx = np.gradient(f)
    rough = cv2.GaussianBlur(np.hypot(gx, gy), (0, 0), 3.0)
    return np.where(rough < 3.0, 255, 0).astype(np.uint8)


def write_toy_dataset(root: Path, counts: dict[str, int], size: int, seed: int = 0) -> Path:
    """A tiny data set in the dataset tool's layout (images/, masks/, index.csv) for tests and smoke runs."""
    import csv

    import cv2

    (root / "images").mkdir(parents=True, exist_ok=True)
    (root / "masks").mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    rows = []
    for split_name, n in counts.items():
        for i in range(n):
            name = f"{split_name}_{i:04d}.png"
            img = structured_image(rng, size, size)
            cv2.imwrite(str(root / "images" / name), img)
            cv2.imwrite(str(root / "masks" / name), toy_mask(img))
            rows.append({"image": f"images/{name}", "mask": f"masks/{name}", "split": split_name})
    with (root / "index.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=["image", "mask", "split"])
        writer.writeheader()
        writer.writerows(rows)
    return root
