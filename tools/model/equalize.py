"""Equalize the value ranges meeting at each U-Net concatenation before int8 conversion.

The converter gives every CONCATENATION input the concat's output scale. When the upsampled
(transpose conv) path spans a much wider range than the encoder skip, the skip tensor — and so
the encoder stage that produces it, whose PReLU output *is* that tensor — is quantized with a
step 10-40x too coarse (measured on the trained model: pixel accuracy 0.89 float -> 0.60 int8).

The fix is an exact float reparametrization: divide the transpose conv's kernel and bias by
k = range(up) / range(skip), and multiply the input channels of the next conv that read the
upsampled half by k. The float function is unchanged; both concat inputs then have one range.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    import keras


def stages(model: keras.Model) -> list[str]:
    """Decoder stage tags (`up0`, `up1`, ...) of a tools.model.unet model."""
    return sorted(
        layer.name.removesuffix("_tconv") for layer in model.layers if layer.name.endswith("_tconv")
    )


def equalize_concat_ranges(model: keras.Model, images: np.ndarray) -> dict[str, float]:
    """Rescale `model` in place (float-exact); returns the factor k applied per decoder stage.

    `images`: float32 [N, H, W, C] normalized inputs used to measure the ranges.
    """
    import keras

    tags = stages(model)
    probes = []
    for tag in tags:
        i = tag.removeprefix("up")
        probes += [model.get_layer(f"{tag}_tconv").output, model.get_layer(f"down{i}_prelu2").output]
    outs = keras.Model(model.inputs, probes).predict(images, batch_size=1, verbose=0)
    factors: dict[str, float] = {}
    for j, tag in enumerate(tags):
        up, skip = outs[2 * j], outs[2 * j + 1]
        r_up, r_skip = float(np.max(np.abs(up))), float(np.max(np.abs(skip)))
        if r_up <= 0 or r_skip <= 0:
            continue
        k = r_up / r_skip
        tconv, conv = model.get_layer(f"{tag}_tconv"), model.get_layer(f"{tag}_conv1")
        kernel, bias = tconv.get_weights()
        tconv.set_weights([kernel / k, bias / k])
        ckernel, cbias = conv.get_weights()
        n_up = kernel.shape[2]  # Conv2DTranspose kernel: (kh, kw, out, in); concat is [up, skip]
        ckernel = ckernel.copy()
        ckernel[:, :, :n_up, :] *= k
        conv.set_weights([ckernel, cbias])
        factors[tag] = round(k, 4)
    return factors


def max_output_change(before: Any, after: Any) -> float:
    """Largest absolute difference of two output arrays (the float function must not change)."""
    return float(np.max(np.abs(np.asarray(before) - np.asarray(after))))
