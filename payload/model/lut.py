"""Lookup tables: the one place where 8-bit ops become table lookups.

An op whose output element is a function of one 8-bit input value and its channel (PRELU with a
constant per-channel alpha, LEAKY_RELU, RELU*, LOGISTIC, 8-bit QUANTIZE) has only 256 x C possible
results, and a 2-class SOFTMAX row is a function of x0 - x1 (511 values). `payload.model.ops`
evaluates the op's own exact kernel on all of them once at load (`codes`, `pair_rows`), so the
tables are exact by construction, and the op then runs as one gather per frame: OpenCV's
multi-channel `cv2.LUT` where available (2-4x faster than numpy), numpy `take` otherwise.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from payload.model.graph import Kernel
from payload.model.kernels.activations import all_codes, lookup_per_channel

codes = all_codes  # every 8-bit value, ordered by its byte: the probe a table is computed on
CV2_MAX_CHANNELS = 512  # OpenCV's channel limit


class TableKernel:
    """A prepared kernel that is a table lookup (the executor lists these in `lut_ops`)."""

    __slots__ = ("_run", "table")

    def __init__(self, run: Kernel, table: np.ndarray) -> None:
        self._run = run
        self.table = table

    def __call__(self, inputs: list[np.ndarray | None]) -> list[np.ndarray]:
        return self._run(inputs)


def per_channel(tables: np.ndarray, shape: tuple[int, ...]) -> TableKernel:
    """Kernel applying byte-indexed tables [C, 256] along the last axis of an input of `shape`.

    C == 1 applies one table to every element; otherwise the last axis of `shape` must be C.
    """
    tables = np.ascontiguousarray(tables.reshape(-1, 256))
    run = _cv2_lookup(tables, shape) or _numpy_lookup(tables)
    return TableKernel(run, tables)


def pair_rows(dtype: np.dtype) -> np.ndarray:
    """The 511 rows [d, 0] / [0, -d] (offset into `dtype`'s range) with every difference d = x0 - x1."""
    lo = int(codes(dtype).min())
    d = np.arange(-255, 256, dtype=np.int64)
    return (np.stack([np.maximum(d, 0), np.maximum(-d, 0)], axis=1) + lo).astype(dtype)


def pair_difference(table: np.ndarray) -> TableKernel:
    """Kernel for a 2-class row function given its outputs on `pair_rows` ([511, 2], by x0 - x1 + 255)."""

    def run(inputs: list[np.ndarray | None]) -> list[np.ndarray]:
        v = inputs[0]
        diff = np.subtract(v[..., 0], v[..., 1], dtype=np.int16)
        diff += 255
        return [table.take(diff, axis=0)]

    return TableKernel(run, table)


def _numpy_lookup(tables: np.ndarray) -> Kernel:
    def run(inputs: list[np.ndarray | None]) -> list[np.ndarray]:
        return [lookup_per_channel(inputs[0], tables)]

    return run


def _cv2_lookup(tables: np.ndarray, shape: tuple[int, ...]) -> Callable | None:
    """The same lookup through OpenCV's LUT; None without cv2 or for shapes it cannot take."""
    channels = tables.shape[0]
    if channels > CV2_MAX_CHANNELS or len(shape) < 1 or 0 in shape or (channels > 1 and len(shape) < 2):
        return None
    try:
        import cv2
    except ImportError:
        return None
    lut = np.ascontiguousarray(tables.T.reshape(1, 256, channels)).view(np.uint8)
    if channels == 1:
        rows_shape: tuple[int, ...] = (1, -1)
    else:
        rows_shape = (-1, int(shape[-2]) if len(shape) >= 3 else 1, channels)
    dtype = tables.dtype

    def run(inputs: list[np.ndarray | None]) -> list[np.ndarray]:
        x = np.ascontiguousarray(inputs[0])
        out = cv2.LUT(x.view(np.uint8).reshape(rows_shape), lut)
        return [out.view(dtype).reshape(x.shape)]

    return run
