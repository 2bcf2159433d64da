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
        rescale_stage(model, tag, k)
        factors[tag] = float(f"{k:.6g}")  # 6 significant digits: `undo_equalization` is exact to 1e-6
    return factors


def rescale_stage(model: keras.Model, tag: str, k: float) -> None:
    """Divide stage `tag`'s transpose conv (kernel and bias) by `k` and multiply the input channels
    of its `conv1` that read the upsampled half by `k` (float-exact; `1 / k` undoes it)."""
    tconv, conv = model.get_layer(f"{tag}_tconv"), model.get_layer(f"{tag}_conv1")
    kernel, bias = tconv.get_weights()
    tconv.set_weights([kernel / k, bias / k])
    ckernel, cbias = conv.get_weights()
    n_up = kernel.shape[2]  # Conv2DTranspose kernel: (kh, kw, out, in); concat is [up, skip]
    ckernel = ckernel.copy()
    ckernel[:, :, :n_up, :] *= k
    conv.set_weights([ckernel, cbias])


def undo_equalization(model: keras.Model, factors: dict[str, float]) -> None:
    """Undo `equalize_concat_ranges` in place, given the factors it returned (recorded in a converted
    model's metadata as `extra.concat_range_equalization`): the weights as they were trained."""
    for tag, k in factors.items():
        rescale_stage(model, tag, 1.0 / float(k))


def balance_factors(model: keras.Model, reference: keras.Model) -> dict[str, float]:
    """Per decoder stage, the k for `rescale_stage` that puts its transpose conv and the upsampled
    half of its `conv1` at the same multiple of their size in `reference` (a freshly initialized
    model of the same spec; sizes as RMS of the kernel).

    Why: each conversion's equalization moves scale from a stage's transpose conv into its conv1,
    and a warm start inherits it, round after round; after a few the transpose convs of the shipped
    model are 40-60x smaller than at initialization and the conv1 halves 130-300x larger. The function is
    the same, but Adam steps every weight by about the learning rate whatever its size, so a
    fine-tune shakes those transpose convs and leaves the conv1 halves frozen. Balanced, both train
    at the pace of a fresh network."""
    factors: dict[str, float] = {}
    for tag in stages(model):
        t = model.get_layer(f"{tag}_tconv").get_weights()[0]
        c = model.get_layer(f"{tag}_conv1").get_weights()[0][:, :, : t.shape[2], :]
        t0 = reference.get_layer(f"{tag}_tconv").get_weights()[0]
        c0 = reference.get_layer(f"{tag}_conv1").get_weights()[0][:, :, : t0.shape[2], :]
        r_t, r_c = rms(t) / rms(t0), rms(c) / rms(c0)
        if r_t > 0 and r_c > 0:
            factors[tag] = float(np.sqrt(r_t / r_c))
    return factors


def rms(a: np.ndarray) -> float:
    """Root mean square of an array: a kernel's size, whatever its shape."""
    return float(np.sqrt(np.mean(np.square(a, dtype=np.float64))))


def max_output_change(before: Any, after: Any) -> float:
    """Largest absolute difference of two output arrays (the float function must not change)."""
    return float(np.max(np.abs(np.asarray(before) - np.asarray(after))))
