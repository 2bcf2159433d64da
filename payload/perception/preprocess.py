"""Camera frame (any size, BGR/BGRA or gray, uint8) -> the model's quantized input, grey or RGB.

Channels: a 1-channel model gets the frame's grey (OpenCV's BT.601 luma), a 3-channel one its colour
in RGB order (the order `tools.dataset` writes and training reads), as the model's metadata
`channels` says; a grey frame fed to a colour model is repeated into R, G and B.

Aspect ratio: the largest centred region of the source with the model's aspect ratio is cropped
(no padding, no stretching), so every model pixel sees real image content and pixel distances are
isotropic, which the landing pixel's clearance relies on. What lies outside the crop is not seen
by the model (for a 16:9 frame and a square model: the left and right 21.9 %).

Resizing is done in two exact steps so that it is fast and the coordinate map stays exact:
an integer box average by `k` (cv2.INTER_AREA with an integer factor) followed by bilinear
interpolation for the remaining factor (< 2, so bilinear does not alias). The crop is trimmed to
a multiple of `k`; where that trim would exceed 1 % (tiny models), `k` is lowered instead, so the
aspect ratio is kept. Both OpenCV steps use the pixel-centre convention
`src = (dst + 0.5) * factor - 0.5`, and such maps compose, so the whole chain is the single affine
map implemented by `CropGeometry.to_source` / `to_model`.

Brightness normalization (metadata `input_normalization`, "none" by default): "median-gamma"
raises the model-size image to the power G per frame, chosen so that its median pixel lands at
mid-grey (`median_gamma`), as the model was trained (`tools.model train --normalize`). A camera's
exposure or gamma then moves the model's input little: a global gamma of the frame is undone
exactly (up to rounding), so what is left to the network is the ground's texture and its
brightness relative to the rest of the view, not its absolute brightness. "median-gamma-half" uses
the square root of that exponent: half of the view's log-brightness offset from mid-grey is removed,
so a camera's gamma g reaches the network as about g ** 0.5 and the absolute brightness, which helps
tell water and dark roofs from ground, is kept at half strength.

Quantization: the network was trained on `pixel * input_scale + input_offset` (model metadata);
the input tensor stores `real / scale + zero_point` (its TensorSpec). Both are folded into one
256-entry lookup table, built once per model (`input_lut`).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from payload.errors import InputError, ModelError
from payload.model.backend import TensorSpec
from payload.model.metadata import CHANNELS, NORMALIZATIONS, NORMALIZE_STRENGTH, ModelMetadata


@dataclass(frozen=True)
class CropGeometry:
    """The source crop box and the model size; exact coordinate maps between the two.

    Coordinates are continuous pixel coordinates with pixel (i, j) centred at (u=j, v=i), as in
    OpenCV. `x0, y0, crop_w, crop_h`: the crop box in source pixels; `k`: the integer pre-reduction.
    """

    src_w: int
    src_h: int
    x0: int
    y0: int
    crop_w: int
    crop_h: int
    model_w: int
    model_h: int
    k: int

    @property
    def sx(self) -> float:
        """Model pixels per source pixel, horizontally."""
        return self.model_w / self.crop_w

    @property
    def sy(self) -> float:
        """Model pixels per source pixel, vertically."""
        return self.model_h / self.crop_h

    def to_source(self, x: np.ndarray | float, y: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Model pixel coordinates -> source pixel coordinates."""
        u = self.x0 + (np.asarray(x, dtype=np.float64) + 0.5) / self.sx - 0.5
        v = self.y0 + (np.asarray(y, dtype=np.float64) + 0.5) / self.sy - 0.5
        return u, v

    def to_model(self, u: np.ndarray | float, v: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Source pixel coordinates -> model pixel coordinates (outside [-0.5, size-0.5]: not seen)."""
        x = (np.asarray(u, dtype=np.float64) - self.x0 + 0.5) * self.sx - 0.5
        y = (np.asarray(v, dtype=np.float64) - self.y0 + 0.5) * self.sy - 0.5
        return x, y

    def source_from_model(self) -> np.ndarray:
        """`to_source` as a 3x3 affine matrix on (x, y, 1), for composing with homographies."""
        return np.array(
            [
                [1.0 / self.sx, 0.0, self.x0 + 0.5 / self.sx - 0.5],
                [0.0, 1.0 / self.sy, self.y0 + 0.5 / self.sy - 0.5],
                [0.0, 0.0, 1.0],
            ]
        )

    def with_model_size(self, model_w: int, model_h: int) -> CropGeometry:
        """The same crop seen at another resolution (e.g. a model output smaller than its input)."""
        return CropGeometry(
            self.src_w, self.src_h, self.x0, self.y0, self.crop_w, self.crop_h, model_w, model_h, self.k
        )


def crop_geometry(src_w: int, src_h: int, model_w: int, model_h: int) -> CropGeometry:
    """The centred crop of the model's aspect ratio, trimmed to a multiple of the pre-reduction `k`."""
    if min(src_w, src_h, model_w, model_h) < 1:
        raise InputError(f"frame size {src_w}x{src_h} or model size {model_w}x{model_h} is empty")
    if src_w * model_h > src_h * model_w:  # source wider than the model: crop left and right
        crop_h = src_h
        crop_w = max(1, min(src_w, round(src_h * model_w / model_h)))
    else:
        crop_w = src_w
        crop_h = max(1, min(src_h, round(src_w * model_h / model_w)))
    k = max(1, min(crop_w // model_w, crop_h // model_h))
    while k > 1 and max((crop_w % k) / crop_w, (crop_h % k) / crop_h) > 0.01:
        k -= 1  # trimming to a multiple of k would distort the aspect by more than 1 %
    crop_w -= crop_w % k
    crop_h -= crop_h % k
    return CropGeometry(
        src_w, src_h, (src_w - crop_w) // 2, (src_h - crop_h) // 2, crop_w, crop_h, model_w, model_h, k
    )


def _check_frame(frame: np.ndarray) -> None:
    if not isinstance(frame, np.ndarray) or frame.dtype != np.uint8:
        raise InputError(f"frame must be a uint8 image array, got {getattr(frame, 'dtype', type(frame))}")


def to_gray(frame: np.ndarray) -> np.ndarray:
    """A uint8 gray (H, W) view/copy of a gray, BGR or BGRA uint8 frame."""
    _check_frame(frame)
    if frame.ndim == 2:
        return frame
    if frame.ndim == 3 and frame.shape[2] == 1:
        return frame[:, :, 0]
    if frame.ndim == 3 and frame.shape[2] == 3:
        return cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    if frame.ndim == 3 and frame.shape[2] == 4:
        return cv2.cvtColor(frame, cv2.COLOR_BGRA2GRAY)
    raise InputError(f"frame shape {frame.shape}: expected HxW gray, HxWx3 BGR or HxWx4 BGRA")


def to_rgb(frame: np.ndarray) -> np.ndarray:
    """A uint8 RGB (H, W, 3) copy of a gray, BGR or BGRA uint8 frame (gray repeated in R, G and B)."""
    _check_frame(frame)
    if frame.ndim == 2 or (frame.ndim == 3 and frame.shape[2] == 1):
        return cv2.cvtColor(np.ascontiguousarray(frame.reshape(frame.shape[:2])), cv2.COLOR_GRAY2RGB)
    if frame.ndim == 3 and frame.shape[2] == 3:
        return cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
    if frame.ndim == 3 and frame.shape[2] == 4:
        return cv2.cvtColor(frame, cv2.COLOR_BGRA2RGB)
    raise InputError(f"frame shape {frame.shape}: expected HxW gray, HxWx3 BGR or HxWx4 BGRA")


def crop_resize(frame: np.ndarray, geo: CropGeometry, channels: int = 1) -> np.ndarray:
    """Crop, convert to gray (channels 1: (model_h, model_w)) or RGB (channels 3: (model_h, model_w, 3))
    and resize, uint8, exactly as `geo` maps; each RGB plane is resized as a gray frame would be."""
    if frame.shape[0] != geo.src_h or frame.shape[1] != geo.src_w:
        got = f"{frame.shape[1]}x{frame.shape[0]}"
        raise InputError(f"frame is {got}, the crop geometry is for {geo.src_w}x{geo.src_h}")
    if channels not in CHANNELS:
        raise ModelError(f"model channels {channels}: expected 1 (grey) or 3 (RGB)")
    crop = frame[geo.y0 : geo.y0 + geo.crop_h, geo.x0 : geo.x0 + geo.crop_w]
    img = to_gray(crop) if channels == 1 else to_rgb(crop)
    size = (geo.model_w, geo.model_h)
    if geo.k > 1:
        img = cv2.resize(img, (geo.crop_w // geo.k, geo.crop_h // geo.k), interpolation=cv2.INTER_AREA)
    if img.shape[1] != geo.model_w or img.shape[0] != geo.model_h:
        img = cv2.resize(img, size, interpolation=cv2.INTER_LINEAR)
    return np.ascontiguousarray(img)


def check_input_spec(spec: TensorSpec, channels: int = 1) -> tuple[int, int]:
    """(height, width) of an 8-bit, fixed-shape NHWC input with `channels` channels (1: NHW too, the
    model's metadata says how many); ModelError otherwise."""
    dtype = np.dtype(spec.dtype)
    if dtype not in (np.dtype(np.uint8), np.dtype(np.int8)):
        raise ModelError(f"model input {spec.name!r} is {dtype}, expected 8-bit (uint8/int8) quantized input")
    shape = tuple(spec.shape)
    if any(int(d) < 1 for d in shape):
        raise ModelError(f"model input {spec.name!r} has a dynamic shape {shape}; a fixed shape is required")
    if channels not in CHANNELS:
        raise ModelError(f"model metadata says channels {channels}: expected 1 (grey) or 3 (RGB)")
    if len(shape) == 4 and shape[0] == 1 and shape[3] == channels:
        return int(shape[1]), int(shape[2])
    if len(shape) == 3 and shape[0] == 1 and channels == 1:
        return int(shape[1]), int(shape[2])
    if len(shape) == 4 and shape[0] == 1 and shape[3] in CHANNELS:
        raise ModelError(
            f"model input {spec.name!r} has {shape[3]} channel{'s' if shape[3] != 1 else ''} but its "
            f"metadata says channels {channels}; "
            "fix the JSON beside the model or re-export it with `python -m tools.model convert`"
        )
    kind = "grayscale" if channels == 1 else "RGB"
    raise ModelError(f"model input {spec.name!r} shape {shape}: expected [1, H, W, {channels}] {kind}")


NORMALIZE_TARGET = 0.5  # median-gamma: the median pixel is mapped to this fraction of full scale
NORMALIZE_GAMMA_RANGE = (0.25, 4.0)  # G is clamped: a near-black or near-white view is not stretched


def median_level(image: np.ndarray) -> int:
    """The (lower) median of a uint8 image's values, all channels together."""
    counts = np.bincount(np.ravel(image), minlength=256)
    return int(np.searchsorted(np.cumsum(counts), (image.size + 1) // 2))


def median_gamma(median: float, strength: float = 1.0) -> float:
    """The exponent G with (median / 255) ** G == NORMALIZE_TARGET, clamped to NORMALIZE_GAMMA_RANGE,
    raised to `strength` (1: the full normalization, 0.5: half of it in log-brightness)."""
    lo, hi = NORMALIZE_GAMMA_RANGE
    m = float(median) / 255.0
    if m <= 0.0:
        g = lo
    elif m >= 1.0:
        g = hi
    else:
        g = float(np.clip(np.log(NORMALIZE_TARGET) / np.log(m), lo, hi))
    return float(g**strength)


def gamma_table(gamma: float) -> np.ndarray:
    """uint8 -> uint8 table of 255 * (v / 255) ** gamma, rounded (0 and 255 stay fixed)."""
    v = np.arange(256, dtype=np.float64) / 255.0
    return np.round(255.0 * v**gamma).astype(np.uint8)


def normalize_image(image: np.ndarray, kind: str) -> np.ndarray:
    """A model-size uint8 image brightness-normalized as the model was trained (`kind`: the metadata's
    `input_normalization`); "none" returns it unchanged."""
    if kind == "none":
        return image
    if kind not in NORMALIZE_STRENGTH:
        raise ModelError(f"input_normalization {kind!r}: expected one of {', '.join(NORMALIZATIONS)}")
    return cv2.LUT(image, gamma_table(median_gamma(median_level(image), NORMALIZE_STRENGTH[kind])))


def input_lut(meta: ModelMetadata, spec: TensorSpec) -> np.ndarray:
    """The 256-entry table pixel -> quantized model input (dtype of the input tensor)."""
    dtype = np.dtype(spec.dtype)
    if not spec.scale or spec.scale <= 0 or not np.isfinite(spec.scale):
        raise ModelError(f"model input {spec.name!r} has no valid quantization scale ({spec.scale})")
    info = np.iinfo(dtype)
    real = np.arange(256, dtype=np.float64) * meta.input_scale + meta.input_offset
    scaled = real / spec.scale
    q = np.sign(scaled) * np.floor(np.abs(scaled) + 0.5) + spec.zero_point  # TFLite rounds half away from 0
    return np.clip(q, info.min, info.max).astype(dtype)


def apply_lut(image: np.ndarray, lut: np.ndarray) -> np.ndarray:
    """Map a uint8 image (gray or RGB: every channel alike) through a 256-entry uint8/int8 table."""
    return cv2.LUT(image, lut.view(np.uint8)).view(lut.dtype)
