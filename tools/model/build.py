"""`python -m tools.model build`: build presets, report parameters, MACs and the Edge TPU mapping.

For each preset the Keras model is built (seeded random weights), quantized with a small
structured representative set and read back by payload.model.edgetpu, which predicts what
`edgetpu_compiler` maps. `--save DIR` also writes each untrained model as DIR/<preset>.keras.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
from pathlib import Path
from typing import Any

from tools.model.unet import HEADS, PRESETS, UNetSpec, build_unet, count_macs, count_params, preset


def spec_from_args(name: str, args: argparse.Namespace) -> UNetSpec:
    """A preset with the command line's variant options applied."""
    overrides: dict[str, Any] = {}
    if getattr(args, "size", None):  # `train` has --crop instead
        overrides.update(height=args.size[0], width=args.size[1])
    if args.bridge is not None:
        overrides["bridge"] = args.bridge
    if args.head is not None:
        overrides["head"] = args.head
    if args.alpha is not None:
        overrides["alpha"] = args.alpha
    return preset(name, multiplier=args.width_multiplier, **overrides)


def report(spec: UNetSpec, seed: int, save: Path | None, edgetpu: bool) -> dict[str, Any]:
    """Params (Keras and arithmetic), MACs, int8 size and the Edge TPU summary of one spec."""
    from tools.model.meta import INPUT_OFFSET, INPUT_SCALE
    from tools.model.quantize import quantize_keras, representative_from_images
    from tools.model.synthetic import structured_images

    model = build_unet(spec, seed=seed)
    if count_params(spec) != model.count_params():
        raise AssertionError(f"{spec.name}: parameter arithmetic disagrees with Keras")
    row: dict[str, Any] = {
        "preset": spec.name,
        "input": f"{spec.height}x{spec.width}x{spec.channels}",
        "filters": list(spec.filters),
        "bridge": spec.bridge,
        "head": spec.head,
        "params": model.count_params(),
        "gmacs": round(count_macs(spec) / 1e9, 3),
    }
    if save is not None:
        save.mkdir(parents=True, exist_ok=True)
        model.save(save / f"{spec.name}.keras")
    if edgetpu:
        from tools.model.verify import edgetpu_summary

        images = structured_images(4, spec.height, spec.width, seed=seed)
        flatbuffer = quantize_keras(model, representative_from_images(images, INPUT_SCALE, INPUT_OFFSET))
        row["tflite_kib"] = round(len(flatbuffer) / 1024)
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / f"{spec.name}.tflite"
            path.write_bytes(flatbuffer)
            row["edgetpu"] = edgetpu_summary(path)
    return row


def format_row(r: dict[str, Any]) -> str:
    tpu = r.get("edgetpu")
    mapping = ""
    if tpu is not None:
        mapping = (
            "all ops on the Edge TPU"
            if tpu["fully_mapped"]
            else (f"{tpu['mapped_ops']} ops on TPU, {tpu['cpu_ops']} on CPU from {tpu['first_cpu_op']}")
        )
    size = f"{r['tflite_kib']:>5} KiB" if "tflite_kib" in r else ""
    return (
        f"{r['preset']:<10} {r['input']:<12} {r['filters']!s:<18} {r['bridge']:>4} {r['head']:<8} "
        f"{r['params']:>9,} {r['gmacs']:>7.3f} {size}  {mapping}"
    )


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "presets", nargs="*", default=list(PRESETS), help=f"presets ({', '.join(PRESETS)}; default all)"
    )
    p.add_argument("--size", type=int, nargs=2, metavar=("H", "W"), help="input size (default the preset's)")
    p.add_argument("--width-multiplier", type=float, default=1.0, help="scale every stage's filters")
    p.add_argument("--bridge", type=int, help="bridge filters (paper: 16, as the author's code does)")
    p.add_argument("--head", choices=HEADS, help="softmax (2 classes) or logistic (1 channel)")
    p.add_argument("--alpha", type=float, help="fixed PReLU alpha (paper code: 0 = ReLU)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--save", type=Path, help="write each untrained model to DIR/<preset>.keras")
    p.add_argument("--no-edgetpu", action="store_true", help="skip the quantize + Edge TPU report step")
    p.add_argument("--json", action="store_true", help="print JSON rows instead of a table")


def main(args: argparse.Namespace) -> int:
    unknown = [n for n in args.presets if n not in PRESETS]
    if unknown:
        print(f"build: error: unknown preset {', '.join(unknown)}; choose from {', '.join(PRESETS)}")
        return 2
    rows = []
    if not args.json:
        print(
            f"{'preset':<10} {'input':<12} {'filters':<18} {'brdg':>4} {'head':<8} {'params':>9} {'GMAC':>7}"
        )
    for name in args.presets:
        try:
            spec = spec_from_args(name, args)
        except ValueError as exc:
            print(f"build: error: {exc}")
            return 2
        row = report(dataclasses.replace(spec, name=name), args.seed, args.save, not args.no_edgetpu)
        rows.append(row)
        if not args.json:
            print(format_row(row), flush=True)
    if args.json:
        print(json.dumps(rows, indent=2))
    return 0
