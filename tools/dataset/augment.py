"""Photometric variety the paper found necessary (so small networks do not key on brightness/color):
sun angle and shadows, brightness, contrast, gamma, blur and sensor noise."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .render import Lighting


@dataclass(frozen=True)
class AugmentOptions:
    """Ranges each image draws from uniformly."""

    sun_elevation_deg: tuple[float, float] = (20.0, 85.0)
    ambient: tuple[float, float] = (0.25, 0.6)
    shadow_prob: float = 0.8  # fraction of images with cast shadows
    brightness: tuple[float, float] = (0.65, 1.35)  # gain
    contrast: tuple[float, float] = (0.7, 1.3)  # scale about the image mean
    gamma: tuple[float, float] = (0.8, 1.25)
    blur_prob: float = 0.4
    blur_sigma_px: tuple[float, float] = (0.4, 1.5)
    noise_sigma: tuple[float, float] = (0.0, 0.03)  # Gaussian noise, fraction of full scale


def sample_lighting(rng: np.random.Generator, opts: AugmentOptions) -> Lighting:
    """A random sun and ambient level."""
    return Lighting(
        sun_elevation_deg=float(rng.uniform(*opts.sun_elevation_deg)),
        sun_azimuth_deg=float(rng.uniform(0.0, 360.0)),
        ambient=float(rng.uniform(*opts.ambient)),
        shadows=bool(rng.random() < opts.shadow_prob),
    )


def photometric(image: np.ndarray, rng: np.random.Generator, opts: AugmentOptions) -> np.ndarray:
    """Apply random gain, contrast, gamma, blur and noise to an image in [0, 1]; returns [0, 1]."""
    out = image.astype(np.float32) * rng.uniform(*opts.brightness)
    mean = float(out.mean())
    out = (out - mean) * rng.uniform(*opts.contrast) + mean
    out = np.clip(out, 0.0, 1.0) ** rng.uniform(*opts.gamma)
    if rng.random() < opts.blur_prob:
        out = cv2.GaussianBlur(out, (0, 0), float(rng.uniform(*opts.blur_sigma_px)))
    out = out + rng.normal(0.0, rng.uniform(*opts.noise_sigma), out.shape).astype(np.float32)
    return np.clip(out, 0.0, 1.0)


def to_uint8(image: np.ndarray) -> np.ndarray:
    """[0, 1] float to 8-bit with rounding."""
    return np.clip(np.round(image * 255.0), 0, 255).astype(np.uint8)
