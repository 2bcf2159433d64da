"""Real ground texture for the procedural terrain: detail patches cut from the safe ground of
hand-labelled real images (train split only), so that rendered grass, dirt, gravel, asphalt and
concrete carry real micro-structure (tracks, cracks, drill rows, clumps, joints) instead of the
renderer's blurred noise.

Why: side by side, the procedural renders' safe ground is smooth noise with painted bands, while a
real dry field is a fine network of tracks and a real depot yard a grid of joints and stains; the
model learnt "fine lines = hazard" and calls such real ground unsafe (models/README.md, issue 9).

A patch becomes multiplicative detail: `patch / blur(patch) - 1` (the local contrast, with the
patch's brightness and slow shading removed, since the procedural material keeps its own colour),
made periodic by a cross-fade (`make_periodic`), and placed in the world at the image's ground
resolution, turned and flipped at random per scene.
Validation images are refused: their scenes must never reach training.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

if TYPE_CHECKING:
    from .ortho import OrthoLabels

GROUND_MATERIALS = ("grass", "dirt", "gravel", "asphalt", "concrete", "moss")
PATCH_SIZES = (256, 192, 128, 96, 64)  # texels; the largest that fits inside the safe ground is cut
MAX_DETAIL = 0.6  # local contrast is clipped to +-this (a stray bright object in a patch stays mild)


@dataclass(frozen=True)
class GroundTexture:
    """A tileable detail texture: (n, n) float32 around 0, its texel size and where it came from."""

    detail: np.ndarray
    metres_per_texel: float
    source: str

    @property
    def period_m(self) -> float:
        """Side of one tile in the world, metres."""
        return self.detail.shape[0] * self.metres_per_texel


def make_periodic(patch: np.ndarray) -> np.ndarray:
    """A square patch made to tile without seams and without mirror chevrons: cross-faded with its
    copy shifted by half a side, whose own seams fall where the original is weighted fully; the
    weights keep the variance of uncorrelated detail (w^2 + (1 - w)^2 is divided out)."""
    n = patch.shape[0]
    ramp = np.sin(np.pi * (np.arange(n) + 0.5) / n) ** 2  # 0 at the borders, 1 in the middle
    w = np.minimum.outer(ramp, ramp).astype(np.float32)
    shifted = np.roll(patch, (n // 2, n // 2), axis=(0, 1))
    return ((w * patch + (1 - w) * shifted) / np.sqrt(w**2 + (1 - w) ** 2)).astype(np.float32)


def local_contrast(gray: np.ndarray, sigma_px: float) -> np.ndarray:
    """gray / blur(gray) - 1, clipped to +-MAX_DETAIL: structure finer than `sigma_px`, no brightness."""
    g = gray.astype(np.float32) + 1.0 / 255.0
    base = cv2.GaussianBlur(g, (0, 0), sigma_px, borderType=cv2.BORDER_REFLECT)
    return np.clip(g / base - 1.0, -MAX_DETAIL, MAX_DETAIL).astype(np.float32)


def cut_textures(
    images: list[OrthoLabels], rng: np.random.Generator, per_image: int = 3
) -> list[GroundTexture]:
    """Up to `per_image` square detail patches from the safe ground of each train-split labelled image.

    ValueError for a validation image (its scene must stay out of training) or when no image has a
    safe square of even the smallest patch size.
    """
    from .ortho import label_raster, no_data, read_rgb  # ortho imports render, render this module
    from .render import LUMA

    out: list[GroundTexture] = []
    for labels in images:
        if labels.split != "train":
            raise ValueError(
                f"{labels.path}: a {labels.split} image; real textures come from train images only"
            )
        rgb = read_rgb(labels.image)
        safe = (label_raster(labels.regions, rgb.shape[:2]) > 0) & ~no_data(rgb)
        gray = rgb @ LUMA
        for size in PATCH_SIZES:
            # centres whose whole size x size square is safe ground
            kernel = np.ones((size, size), np.uint8)
            inner = cv2.erode(safe.astype(np.uint8), kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0)
            rows, cols = np.nonzero(inner)
            if len(rows):
                break
        else:
            continue
        picks = rng.choice(len(rows), size=min(per_image, len(rows)), replace=False)
        for k in picks:
            r0, c0 = rows[k] - size // 2, cols[k] - size // 2
            patch = gray[r0 : r0 + size, c0 : c0 + size]
            detail = local_contrast(patch, sigma_px=size / 8.0)
            out.append(GroundTexture(make_periodic(detail), labels.gsd_m, f"{labels.scene}@{r0},{c0}"))
    if not out:
        raise ValueError(f"no safe square of {PATCH_SIZES[-1]} px in any of {len(images)} label files")
    return out


def choose_for_materials(
    bank: list[GroundTexture], seed: tuple[int, ...], material_ids: dict[str, int]
) -> dict[int, GroundTexture]:
    """Which bank texture each ground material of a scene wears (seeded: same seed, same choice)."""
    rng = np.random.default_rng([*seed, 77])
    families = sorted({t.source.split("-")[0] for t in bank})  # seneca, neon, detectree, ... weigh alike
    chosen = {}
    for m in GROUND_MATERIALS:
        family = families[int(rng.integers(len(families)))]
        pool = [t for t in bank if t.source.split("-")[0] == family]
        tex = pool[int(rng.integers(len(pool)))]
        detail = np.rot90(tex.detail, int(rng.integers(4)))
        detail = detail[:, ::-1] if rng.random() < 0.5 else detail
        turned = GroundTexture(np.ascontiguousarray(detail), tex.metres_per_texel, tex.source)
        chosen[material_ids[m]] = turned
    return chosen
