"""Model output -> P(safe) and P(danger) planes, using the class order from the model metadata.

A softmax head with C >= 2 channels: P(safe) is the `safe_class` channel and P(danger) the sum of
all other channels (clipped to 1). A 1-channel logistic head: its one class name says what the
output is the probability of; the other plane is its complement.
"""

from __future__ import annotations

import numpy as np

from payload.errors import ModelError
from payload.model.metadata import ModelMetadata


def safe_danger(probabilities: np.ndarray, meta: ModelMetadata) -> tuple[np.ndarray, np.ndarray]:
    """(P(safe), P(danger)) float32 [H, W] from an [H, W, C] (or [1, H, W, C] / [H, W]) array."""
    p = np.asarray(probabilities)
    if p.ndim == 4 and p.shape[0] == 1:
        p = p[0]
    if p.ndim == 2:
        p = p[:, :, None]
    if p.ndim != 3:
        raise ModelError(f"model output probabilities have shape {p.shape}; expected [H, W, C]")
    channels = p.shape[2]
    p = p.astype(np.float32, copy=False)
    if channels == 1:
        if len(meta.classes) != 1:
            raise ModelError(
                f"model has a 1-channel output but its metadata lists classes {list(meta.classes)}; "
                "a logistic head needs exactly one class name"
            )
        plane = p[:, :, 0]
        if meta.classes[0] == meta.safe_class:
            return plane, 1.0 - plane
        return 1.0 - plane, plane
    if channels != len(meta.classes):
        raise ModelError(
            f"model output has {channels} channels but its metadata lists "
            f"{len(meta.classes)} classes {list(meta.classes)}"
        )
    idx = meta.safe_index
    p_safe = p[:, :, idx]
    p_danger = p[:, :, 1 - idx] if channels == 2 else np.minimum(p.sum(axis=2) - p_safe, 1.0)
    return p_safe, p_danger
