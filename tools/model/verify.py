"""The three checks of a converted model (no TensorFlow needed except for the float predictor).

1. payload's numpy emulator equals LiteRT BUILTIN_REF exactly (every output byte);
2. agreement of the uint8 model's argmax with the float model's on the test split, and each
   one's pixel accuracy against the masks;
3. the Edge TPU compatibility report of payload.model.edgetpu.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from payload.model.backends import open_backend


@dataclass(frozen=True)
class ExactCheck:
    """Emulator vs BUILTIN_REF over `images` inputs: `mismatches` output elements out of `elements`."""

    images: int
    elements: int
    mismatches: int
    max_abs_diff: int

    @property
    def exact(self) -> bool:
        return self.images > 0 and self.mismatches == 0


def emulator_vs_reference(model_path: Path, images: Sequence[np.ndarray]) -> ExactCheck:
    """Run each uint8 image through the numpy emulator and LiteRT BUILTIN_REF; count differences."""
    emu = open_backend(model_path, "numpy")
    ref = open_backend(model_path, "litert", resolver="ref")
    try:
        elements = mismatches = worst = 0
        for img in images:
            x = frame_for(emu.input.shape, img)
            a, b = emu.infer(x).outputs, ref.infer(x).outputs
            for (_, va), (_, vb) in zip(sorted(a.items()), sorted(b.items()), strict=True):
                d = np.abs(va.astype(np.int32) - vb.astype(np.int32))
                elements += d.size
                mismatches += int(np.count_nonzero(d))
                worst = max(worst, int(d.max(initial=0)))
        return ExactCheck(len(images), elements, mismatches, worst)
    finally:
        emu.close()
        ref.close()


def frame_for(shape: tuple[int, ...], img: np.ndarray) -> np.ndarray:
    """A uint8 [H, W] (grey) or [H, W, 3] (RGB) image shaped as the model's [1, H, W, C] input."""
    return np.asarray(img, np.uint8).reshape(shape)


def safe_map(probabilities: np.ndarray, safe_index: int) -> np.ndarray:
    """bool [H, W]: the argmax is the safe class (2-class) or P(safe) > 0.5 (1-channel logistic)."""
    p = np.asarray(probabilities)
    if p.ndim == 4:
        p = p[0]
    if p.shape[-1] == 1:
        return p[..., 0] > 0.5
    return np.argmax(p, axis=-1) == safe_index


@dataclass(frozen=True)
class Agreement:
    """Pixel agreement of the int8 and float safe maps, and each one's accuracy vs the masks."""

    images: int
    int8_vs_float: float
    int8_accuracy: float
    float_accuracy: float

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def agreement(
    model_path: Path,
    float_predict: Callable[[np.ndarray], np.ndarray],
    images: Sequence[np.ndarray],
    masks: Sequence[np.ndarray],
    *,
    input_scale: float,
    input_offset: float,
    safe_index: int,
) -> Agreement:
    """Compare the uint8 model with `float_predict` on normalized inputs.

    The uint8 model runs on LiteRT's default (XNNPACK) kernels: ~50x faster than BUILTIN_REF and
    within 1-2 LSB of it (kernels spec §5), which does not matter for a pixel accuracy.
    """
    ref = open_backend(model_path, "litert")
    agree = acc_q = acc_f = total = 0
    try:
        for img, mask in zip(images, masks, strict=True):
            q = safe_map(ref.infer(frame_for(ref.input.shape, img)).probabilities, safe_index)
            x = img.astype(np.float32) * np.float32(input_scale) + np.float32(input_offset)
            f = safe_map(float_predict(x.reshape(1, *x.shape[:2], -1)), safe_index)
            agree += int(np.count_nonzero(q == f))
            acc_q += int(np.count_nonzero(q == mask))
            acc_f += int(np.count_nonzero(f == mask))
            total += mask.size
    finally:
        ref.close()
    if total == 0:
        return Agreement(0, float("nan"), float("nan"), float("nan"))
    return Agreement(len(images), agree / total, acc_q / total, acc_f / total)


def edgetpu_summary(model_path: Path) -> dict[str, Any]:
    """payload.model.edgetpu's report in short: fully mapped?, counts, the ops left on the CPU."""
    from payload.model.edgetpu import edgetpu_report
    from payload.model.reader import load_model

    report = edgetpu_report(load_model(model_path))
    return {
        "fully_mapped": report.fully_mapped,
        "mapped_ops": report.mapped_ops,
        "cpu_ops": report.cpu_ops,
        "cpu_op_names": sorted({o.opcode for o in report.ops if not o.on_tpu}),
        "first_cpu_op": None if report.cut_index is None else report.ops[report.cut_index].opcode,
        "cut_reason": None if report.cut_index is None else report.ops[report.cut_index].reason,
        "parameter_bytes": report.parameter_bytes,
        "fits_cache": report.fits_cache,
        "model_issues": list(report.model_issues),
    }
