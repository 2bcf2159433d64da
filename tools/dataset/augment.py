"""Photometric variety the paper found necessary (so small networks do not key on brightness/color):
sun angle and shadows, brightness, contrast, gamma, blur and sensor noise."""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

from .render import LUMA, Lighting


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
    glint_prob: float = 0.0  # fraction of images with sun glints on water (0: no draw at all)


def sample_lighting(rng: np.random.Generator, opts: AugmentOptions) -> Lighting:
    """A random sun and ambient level (and sun glints on water when `opts.glint_prob` > 0)."""
    light = Lighting(
        sun_elevation_deg=float(rng.uniform(*opts.sun_elevation_deg)),
        sun_azimuth_deg=float(rng.uniform(0.0, 360.0)),
        ambient=float(rng.uniform(*opts.ambient)),
        shadows=bool(rng.random() < opts.shadow_prob),
    )
    if opts.glint_prob > 0 and rng.random() < opts.glint_prob:
        light = replace(light, glints=float(rng.uniform(0.05, 1.0)))
    return light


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


@dataclass(frozen=True)
class CameraEffects:
    """What a real gimbal camera varies beyond the light (issue 9): colour-to-grey weights, exposure,
    gamma, contrast, vignetting, haze, cloud shadows, defocus and motion blur, sensor noise and
    JPEG/video compression. Each image draws once from these ranges."""

    luma_prob: float = 0.4  # standard luma weights; else random channel weights
    single_channel_prob: float = 0.1  # one channel only (filters, NIR-adapted cameras)
    exposure: tuple[float, float] = (0.6, 1.5)
    gamma: tuple[float, float] = (0.7, 1.4)
    contrast: tuple[float, float] = (0.6, 1.4)
    vignetting: tuple[float, float] = (0.0, 0.45)  # corner darkening
    haze_prob: float = 0.3
    haze: tuple[float, float] = (0.0, 0.35)  # blend toward a bright veil
    cloud_shadow_prob: float = 0.3
    defocus_prob: float = 0.4
    defocus_sigma_px: tuple[float, float] = (0.3, 2.0)
    motion_prob: float = 0.25
    motion_px: tuple[float, float] = (2.0, 9.0)
    noise_sigma: tuple[float, float] = (0.0, 0.035)
    jpeg_prob: float = 0.6
    jpeg_quality: tuple[int, int] = (25, 95)
    white_balance: float = 1.2  # colour images: each channel's gain within [1/x, x] (log-uniform)
    saturation: tuple[float, float] = (0.6, 1.3)  # colour images: chroma scaled by this


def random_gray(rgb: np.ndarray, rng: np.random.Generator, opts: CameraEffects) -> np.ndarray:
    """RGB in [0, 1] to one channel with weights a camera, a filter or a conversion might use."""
    u = rng.random()
    if u < opts.luma_prob:
        w = LUMA
    elif u < opts.luma_prob + opts.single_channel_prob:
        w = np.eye(3)[rng.integers(3)]
    else:
        w = rng.dirichlet([2.0, 2.0, 2.0])
    return (rgb @ w.astype(np.float32)).astype(np.float32)


def random_colour(rgb: np.ndarray, rng: np.random.Generator, opts: CameraEffects) -> np.ndarray:
    """RGB in [0, 1] as another camera might render it: white-balance gains per channel and a
    saturation change (for colour data sets; `random_gray` is the grey counterpart)."""
    gains = np.exp(rng.uniform(-1.0, 1.0, 3) * np.log(opts.white_balance)).astype(np.float32)
    out = rgb.astype(np.float32) * gains
    luma = (out @ LUMA.astype(np.float32))[..., None]
    return luma + (out - luma) * np.float32(rng.uniform(*opts.saturation))


def camera_image(
    rgb: np.ndarray, rng: np.random.Generator, opts: CameraEffects, *, colour: bool = False
) -> np.ndarray:
    """One random camera's picture of a rendered RGB view in [0, 1]: grey [H, W] (random colour-to-grey
    weights) or, with `colour`, RGB [H, W, 3] (random white balance and saturation), then the
    camera effects."""
    base = random_colour(rgb, rng, opts) if colour else random_gray(rgb, rng, opts)
    return camera_effects(base, rng, opts)


def to_png(image: np.ndarray) -> np.ndarray:
    """[0, 1] grey [H, W] or RGB [H, W, 3] to the 8-bit array `cv2.imwrite` writes (BGR order)."""
    out = to_uint8(image)
    return cv2.cvtColor(out, cv2.COLOR_RGB2BGR) if out.ndim == 3 else out


def _low_frequency(rng: np.random.Generator, shape: tuple[int, int], cells: int) -> np.ndarray:
    small = rng.random((cells, cells)).astype(np.float32)
    return cv2.resize(small, (shape[1], shape[0]), interpolation=cv2.INTER_CUBIC)


def camera_effects(image: np.ndarray, rng: np.random.Generator, opts: CameraEffects) -> np.ndarray:
    """Apply one random draw of `opts` to a gray [H, W] or RGB [H, W, 3] image in [0, 1] (the same
    light, blur and compression on every channel, noise per channel); returns [0, 1] float32."""
    h, w = image.shape[:2]
    out = image.astype(np.float32)

    def per_pixel(a: np.ndarray) -> np.ndarray:  # an [H, W] factor for every channel
        return a[..., None] if out.ndim == 3 else a

    if rng.random() < opts.cloud_shadow_prob:
        field = np.clip(_low_frequency(rng, (h, w), int(rng.integers(2, 5))), 0, 1)
        shade = 1.0 - rng.uniform(0.2, 0.5) * (field > rng.uniform(0.4, 0.7)).astype(np.float32)
        out = out * per_pixel(shade)
        out = cv2.GaussianBlur(out, (0, 0), 1.0)
    out = out * rng.uniform(*opts.exposure)
    mean = float(out.mean())
    out = (out - mean) * rng.uniform(*opts.contrast) + mean
    out = np.clip(out, 0.0, 1.0) ** rng.uniform(*opts.gamma)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    r2 = ((xx - w / 2) ** 2 + (yy - h / 2) ** 2) / ((w / 2) ** 2 + (h / 2) ** 2)
    out = out * per_pixel(1.0 - rng.uniform(*opts.vignetting) * r2)
    if rng.random() < opts.haze_prob:
        a = rng.uniform(*opts.haze)
        out = out * (1 - a) + a * rng.uniform(0.7, 1.0)
    if rng.random() < opts.defocus_prob:
        out = cv2.GaussianBlur(out, (0, 0), float(rng.uniform(*opts.defocus_sigma_px)))
    if rng.random() < opts.motion_prob:
        n = round(rng.uniform(*opts.motion_px)) | 1
        k = np.zeros((n, n), np.float32)
        k[n // 2, :] = 1.0 / n
        rot = cv2.getRotationMatrix2D((n / 2 - 0.5, n / 2 - 0.5), float(rng.uniform(0, 180)), 1.0)
        k = cv2.warpAffine(k, rot, (n, n))
        out = cv2.filter2D(out, -1, k / max(float(k.sum()), 1e-6))
    out = out + rng.normal(0.0, rng.uniform(*opts.noise_sigma), out.shape).astype(np.float32)
    out = np.clip(out, 0.0, 1.0)
    if rng.random() < opts.jpeg_prob:
        q = int(rng.integers(opts.jpeg_quality[0], opts.jpeg_quality[1] + 1))
        ok, buf = cv2.imencode(".jpg", to_png(out), [cv2.IMWRITE_JPEG_QUALITY, q])
        if ok and out.ndim == 3:
            back = cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
            out = back.astype(np.float32) / 255.0
        elif ok:
            out = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE).astype(np.float32) / 255.0
    return out
