"""`python -m tools.model warmstart MODEL.tflite --out START.keras`: recover float weights from a
full-integer U-Net and write them as a Keras model of the same preset, to fine-tune a shipped model
on new data (`train --init-from START.keras`) instead of starting from random weights.

Each CONV_2D / TRANSPOSE_CONV of the .tflite, in execution order, gives the Keras layer of the same
order its weights (int8 per channel, dequantized: `scale * (q - zero_point)`) and bias (int32 at
`input_scale * weight_scale`). The conversion's range equalization is float-exact (positive
per-channel scales commute with the fixed-alpha PReLU), so the recovered network computes the
converted function up to rounding. The Keras model is checked against the .tflite on one input.

`--widen M` writes the same function in a network M times as wide (`tools/model/widen.py`), to
fine-tune with more capacity: `train --preset P --width-multiplier M --init-from START.keras`.
`--width-multiplier W` recovers a network that was trained W times as wide (a widened one, to train on).
`--unequalize` divides the equalization back out with the factors recorded in the metadata beside
the .tflite (`extra.concat_range_equalization`): the weights as they were trained, not only the same
function, which is what a weight average with another model of the same run needs (`average`).
`--rebalance` puts each decoder stage's transpose conv and its conv1 back at a fresh network's
relative sizes (`equalize.balance_factors`; the same function): rounds of convert + warm start pile
the equalization factors up, and a fine-tune then trains those layers at very different paces.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from payload.errors import PayloadError
from payload.model.graph import Tensor
from payload.model.reader import load_model
from tools.model.build import spec_from_args
from tools.model.equalize import balance_factors, rescale_stage, undo_equalization
from tools.model.unet import PRESETS, build_unet
from tools.model.widen import CONVS, widen_into


def _dequantize(tensor: Tensor) -> np.ndarray:
    q = tensor.quant
    data = tensor.data.astype(np.float64)
    shape = [1] * data.ndim
    shape[q.axis] = -1
    return (data - q.zero_point.reshape(shape)) * q.scale.reshape(shape).astype(np.float64)


def recovered_weights(tflite: Path) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(op kind, Keras-layout kernel, bias) for each conv/transpose conv, in execution order."""
    graph = load_model(tflite)
    out = []
    for op in graph.operators:
        if op.opcode == "CONV_2D":
            src, w, b = (graph.tensors[i] for i in op.inputs[:3])
            kernel = _dequantize(w).transpose(1, 2, 3, 0)  # [out,kh,kw,in] -> [kh,kw,in,out]
        elif op.opcode == "TRANSPOSE_CONV":
            w, src = graph.tensors[op.inputs[1]], graph.tensors[op.inputs[2]]
            b = graph.tensors[op.inputs[3]] if len(op.inputs) > 3 and op.inputs[3] >= 0 else None
            kernel = _dequantize(w).transpose(1, 2, 0, 3)  # [out,kh,kw,in] -> [kh,kw,out,in]
        else:
            continue
        in_scale = float(src.quant.scale[0])
        w_scale = w.quant.scale.astype(np.float64)
        bias = np.zeros(kernel.shape[-1 if op.opcode == "CONV_2D" else 2])
        if b is not None and b.data is not None:
            bias = b.data.astype(np.float64) * in_scale * w_scale
        out.append((op.opcode, kernel.astype(np.float32), bias.astype(np.float32)))
    return out


def _spec_args(alpha: float | None, width_multiplier: float = 1.0) -> argparse.Namespace:
    return argparse.Namespace(width_multiplier=width_multiplier, bridge=None, head=None, alpha=alpha)


def warm_model(
    tflite: Path, preset: str = "paper", alpha: float | None = 0.1, width_multiplier: float = 1.0
) -> Any:
    """A Keras U-Net of `preset` (at `width_multiplier`) carrying the .tflite's recovered weights."""
    model = build_unet(spec_from_args(preset, _spec_args(alpha, width_multiplier)))
    layers = [ly for ly in model.layers if type(ly).__name__ in CONVS]
    weights = recovered_weights(tflite)
    if len(layers) != len(weights):
        raise ValueError(f"{tflite}: {len(weights)} convolutions, the {preset} preset has {len(layers)}")
    wide = f" x{width_multiplier:g}" if width_multiplier != 1.0 else ""
    for layer, (kind, kernel, bias) in zip(layers, weights, strict=True):
        want = "Conv2DTranspose" if kind == "TRANSPOSE_CONV" else "Conv2D"
        if type(layer).__name__ != want or tuple(layer.kernel.shape) != kernel.shape:
            raise ValueError(
                f"{tflite}: {kind} {kernel.shape} does not fit layer {layer.name} of {preset}{wide}"
                " (give the network's --width-multiplier)"
            )
        layer.set_weights([kernel, bias])
    return model


def equalization_factors(tflite: Path) -> dict[str, float]:
    """The range equalization factors recorded in the metadata beside `tflite` ({} when none ran)."""
    meta = tflite.with_suffix(".json")
    try:
        extra = json.loads(meta.read_text()).get("extra", {})
    except (OSError, ValueError) as exc:
        raise ValueError(f"{meta}: cannot read the equalization factors ({exc})") from exc
    factors = extra.get("concat_range_equalization") or {}
    bad = f"{meta}: extra.concat_range_equalization is not a map of positive factors"
    try:
        out = {str(tag): float(k) for tag, k in factors.items()}
    except (AttributeError, TypeError, ValueError) as exc:
        raise ValueError(bad) from exc
    if not all(k > 0 for k in out.values()):
        raise ValueError(bad)
    return out


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The verb's options."""
    p.add_argument("model", type=Path, help="full-integer .tflite of the same preset")
    p.add_argument("--out", type=Path, required=True, help="Keras model to write (.keras)")
    p.add_argument("--preset", choices=list(PRESETS), default="paper")
    p.add_argument("--alpha", type=float, default=0.1, help="the fixed PReLU alpha it was trained with")
    p.add_argument(
        "--width-multiplier",
        type=float,
        default=1.0,
        help="the .tflite's width multiplier (as trained: `train --width-multiplier`)",
    )
    p.add_argument(
        "--widen",
        type=float,
        default=1.0,
        metavar="M",
        help="write the same function in a network M times as wide (train it with --width-multiplier"
        " M times the .tflite's)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the added channels' random weights")
    p.add_argument(
        "--unequalize",
        action="store_true",
        help="undo the conversion's range equalization (factors from the .json beside the .tflite):"
        " the trained weights themselves, for `average`",
    )
    p.add_argument(
        "--rebalance",
        action="store_true",
        help="give each decoder stage's transpose conv and conv1 a fresh network's relative sizes"
        " (same function; for a fine-tune of a model that went through several conversions)",
    )


def main(args: argparse.Namespace) -> int:
    """Write the warm-start Keras model; 2 with one line when the .tflite does not fit the preset."""
    try:
        if args.widen < 1.0:
            raise ValueError(f"--widen {args.widen} must be >= 1")
        if args.width_multiplier <= 0.0:
            raise ValueError(f"--width-multiplier {args.width_multiplier} must be > 0")
        model = warm_model(args.model, args.preset, args.alpha, args.width_multiplier)
        if args.unequalize:
            undo_equalization(model, equalization_factors(args.model))
        if args.widen != 1.0:
            spec = spec_from_args(args.preset, _spec_args(args.alpha, args.width_multiplier * args.widen))
            model = widen_into(model, build_unet(spec), seed=args.seed)
        if args.rebalance:
            wm = args.width_multiplier * args.widen
            fresh = build_unet(spec_from_args(args.preset, _spec_args(args.alpha, wm)), seed=args.seed)
            for tag, k in balance_factors(model, fresh).items():
                rescale_stage(model, tag, k)
        model.save(args.out)
    except (ValueError, OSError, PayloadError) as exc:
        print(f"warmstart: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {args.out}")
    return 0
