"""Function-preserving widening of a trained U-Net: a wider network that computes what the narrower
one computes, so a fine-tune can spend the added capacity without first relearning what it knew.

Every convolution of the narrow model sits in the wide model's kernel at the old channels' places:
the first `c_old` slots of each tensor, and for a skip concatenation `concat(a, b)` the slots
`[0, a_old)` and `[a_new, a_new + b_old)`. The added output channels get random incoming weights
(He-normal, scaled down by `noise`) and zero bias; every weight from an added channel into an old
one is zero. The old channels therefore never see the new ones, and the head (whose two outputs are
all old) computes the narrow function exactly; the new channels' outgoing weights start at zero and
receive gradients at the first step (their activations are not zero). Max-pooling, the fixed-alpha
PReLU and Dropout act per channel, so they carry the slot maps unchanged.
"""

from __future__ import annotations

from typing import Any

import numpy as np

CONVS = ("Conv2D", "Conv2DTranspose")
_PER_CHANNEL = ("PReLU", "MaxPooling2D", "Dropout")


def _sources(layer: Any) -> list[str]:
    inputs = layer.input if isinstance(layer.input, list) else [layer.input]
    return [t._keras_history[0].name for t in inputs]


def _slot_maps(narrow: Any, wide: Any) -> dict[str, np.ndarray]:
    """For each layer name: where the narrow model's output channels live in the wide model's."""
    maps: dict[str, np.ndarray] = {}
    for layer in narrow.layers:
        kind = type(layer).__name__
        if kind == "InputLayer" or kind in CONVS:
            maps[layer.name] = np.arange(int(layer.output.shape[-1]))
        elif kind in _PER_CHANNEL:
            maps[layer.name] = maps[_sources(layer)[0]]
        elif kind == "Concatenate":
            parts, offset = [], 0
            for src in _sources(layer):
                parts.append(maps[src] + offset)
                offset += int(wide.get_layer(src).output.shape[-1])
            maps[layer.name] = np.concatenate(parts)
        else:
            raise ValueError(f"widen: layer {layer.name} ({kind}) is not one the U-Net uses")
    return maps


def widen_into(narrow: Any, wide: Any, *, seed: int = 0, noise: float = 0.1) -> Any:
    """Set `wide`'s weights (same layer names, every width >= narrow's) so that it computes what
    `narrow` computes; returns `wide`. `noise` scales the added channels' random incoming weights."""
    rng = np.random.default_rng(seed)
    maps = _slot_maps(narrow, wide)
    for layer in narrow.layers:
        kind = type(layer).__name__
        if kind not in CONVS:
            continue
        target = wide.get_layer(layer.name)
        kernel, bias = (np.asarray(w) for w in layer.get_weights())
        new_shape = tuple(int(d) for d in target.kernel.shape)
        rows = maps[_sources(layer)[0]]  # input-channel slots
        # Conv2D kernels are [kh, kw, in, out], Conv2DTranspose kernels [kh, kw, out, in]
        in_axis, out_axis = (2, 3) if kind == "Conv2D" else (3, 2)
        c_in, c_out = new_shape[in_axis], new_shape[out_axis]
        old_out = kernel.shape[out_axis]
        if c_in < kernel.shape[in_axis] or c_out < old_out:
            raise ValueError(f"widen: layer {layer.name} is narrower in the wide model")
        fan_in = new_shape[0] * new_shape[1] * c_in
        new = np.zeros(new_shape, dtype=np.float32)
        added = [slice(None)] * 4
        added[out_axis] = slice(old_out, c_out)
        new[tuple(added)] = rng.normal(0.0, noise * np.sqrt(2.0 / fan_in), new[tuple(added)].shape)
        axes = [np.arange(new_shape[0]), np.arange(new_shape[1]), rows, rows]
        axes[out_axis] = np.arange(old_out)
        new[np.ix_(*axes)] = kernel
        new_bias = np.zeros(c_out, dtype=np.float32)
        new_bias[:old_out] = bias
        target.set_weights([new, new_bias])
    return wide
