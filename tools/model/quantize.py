"""Full-integer post-training quantization of a Keras model with the real TF converter.

uint8 input and output, int8 internals (per-channel weights), fixed shapes: what the Edge TPU
compiler accepts (shared/specs/tflite-int8-kernels.md §4 and §6). The representative data set is
a callable yielding float32 batches already normalized the way the model was trained.
"""

from __future__ import annotations

import contextlib
import io
from collections.abc import Callable, Iterable, Iterator
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import keras

Representative = Callable[[], Iterable[list[np.ndarray]]]


def ramp_like(image: np.ndarray) -> np.ndarray:
    """A uint8 image of `image`'s shape whose columns run 0..255.

    Calibrating with it pins the input tensor's range to exactly [0, 255] pixels, so the uint8
    input quantization is the pixel mapping itself (scale = input_scale, zero point from offset)
    and a raw camera byte can be fed without re-quantizing.
    """
    w = image.shape[1]
    row = np.rint(np.linspace(0, 255, w)).astype(np.uint8)
    return np.broadcast_to(row.reshape(1, w, *([1] * (image.ndim - 2))), image.shape).copy()


def representative_from_images(
    images: Iterable[np.ndarray], input_scale: float, input_offset: float, *, anchor_range: bool = True
) -> Representative:
    """A representative-dataset callable from 8-bit [H, W] or [H, W, C] images (plus a 0..255 ramp)."""
    frames = [np.asarray(im) for im in images]
    if anchor_range and frames:
        frames.append(ramp_like(frames[0]))

    def gen() -> Iterator[list[np.ndarray]]:
        for im in frames:
            x = im.astype(np.float32) * np.float32(input_scale) + np.float32(input_offset)
            if x.ndim == 2:
                x = x[..., None]
            yield [x[None]]

    return gen


def quantize_keras(model: keras.Model, representative: Representative) -> bytes:
    """The .tflite flatbuffer of `model`: uint8 I/O, int8 internals, TFLITE_BUILTINS_INT8 only."""
    import tensorflow as tf

    shape = tuple(model.inputs[0].shape)
    if shape[0] != 1 or any(d is None for d in shape):
        raise ValueError(f"model input shape {shape} must be fully fixed with batch 1 (Edge TPU)")
    converter = tf.lite.TFLiteConverter.from_keras_model(model)
    converter.optimizations = [tf.lite.Optimize.DEFAULT]
    converter.representative_dataset = representative
    converter.target_spec.supported_ops = [tf.lite.OpsSet.TFLITE_BUILTINS_INT8]
    converter.inference_input_type = tf.uint8
    converter.inference_output_type = tf.uint8
    with contextlib.redirect_stdout(io.StringIO()):  # TF prints the SavedModel signature to stdout
        return bytes(converter.convert())


def activation_maxima(
    model: keras.Model, images: list[np.ndarray], input_scale: float, input_offset: float
) -> np.ndarray:
    """[images, layers] largest |activation| of each image in every layer the converter quantizes
    (each layer output of the Keras model), float32, batch 1."""
    import keras as _keras

    layers = [layer for layer in model.layers[1:] if layer.name != "head"]
    probe = _keras.Model(model.inputs, [layer.output for layer in layers])
    rows = []
    for im in images:
        x = im.astype(np.float32) * np.float32(input_scale) + np.float32(input_offset)
        outs = probe.predict(x.reshape(1, *x.shape[:2], -1), verbose=0)
        rows.append([float(np.max(np.abs(o))) for o in outs])
    return np.asarray(rows, dtype=np.float64)


def trimmed_selection(maxima: np.ndarray, quantile: float, minimum: int) -> list[int]:
    """Indices of the images whose activation maxima stay within each layer's `quantile` over all
    images (at least the `minimum` least extreme ones), least extreme first.

    The converter calibrates each tensor to the min/max over the representative images, so a few
    images with rare large activations make the step of every tensor coarse for all the others
    (measured: typical real frames used a tenth of their encoder tensors' int8 range). Leaving the
    most extreme images out is percentile calibration by image selection: rare outliers clip,
    typical frames keep a fine step.
    """
    if not 0.0 < quantile <= 1.0:
        raise ValueError(f"calibration quantile {quantile} must be in (0, 1]")
    limits = np.quantile(maxima, quantile, axis=0)
    score = (maxima / np.maximum(limits, 1e-12)).max(axis=1)
    order = [int(i) for i in np.argsort(score, kind="stable")]
    within = [i for i in order if score[i] <= 1.0 + 1e-9]
    return within if len(within) >= minimum else order[: min(minimum, len(order))]
