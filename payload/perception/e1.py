"""E1: box blur that merges sparse unsafe pixels into contiguous unsafe regions.

Exactly: count the unsafe pixels in the k x k box around each pixel (borders reflected,
OpenCV BORDER_REFLECT_101); the pixel becomes unsafe when that count is more than
`threshold * k * k`, i.e. when the blurred (normalized box) unsafe mask exceeds `threshold`.
The result is OR-ed with the input, so E1 only ever adds unsafe pixels, never removes one.
`threshold = 0` makes E1 a dilation by the k x k square (any unsafe neighbour rejects);
the default 0.1 (the config key perception.e1_threshold) rejects a pixel when more than a tenth
of its neighbourhood is unsafe, so that scattered hazard pixels become one region while isolated
single noise pixels do not grow.
"""

from __future__ import annotations

import cv2
import numpy as np

from payload.config import PerceptionConfig
from payload.model.metadata import ModelMetadata

# The defaults are defined once: the config key perception.e1_threshold and the metadata's e1_kernel.
DEFAULT_KERNEL = ModelMetadata.e1_kernel
DEFAULT_THRESHOLD = PerceptionConfig.e1_threshold


def box_blur_unsafe(
    unsafe: np.ndarray, kernel: int = DEFAULT_KERNEL, threshold: float = DEFAULT_THRESHOLD
) -> np.ndarray:
    """The E1 mask (bool, same shape) of a boolean unsafe mask."""
    if kernel < 1 or kernel % 2 == 0:
        raise ValueError(f"E1 kernel {kernel} must be an odd number >= 1")
    if kernel == 1:
        return unsafe.copy()
    as_u8 = np.ascontiguousarray(unsafe).view(np.uint8)
    counts = cv2.boxFilter(
        as_u8, cv2.CV_16U, (kernel, kernel), normalize=False, borderType=cv2.BORDER_REFLECT_101
    )
    return (counts > threshold * kernel * kernel) | unsafe
