"""`payload info MODEL.tflite [--json]`: tensors, ops, parameters, MACs and the Edge TPU report."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

DESCRIPTION = (
    "Describe a .tflite model: inputs/outputs with quantization, op counts and versions, parameter "
    "bytes, MACs per frame and the expected Edge TPU mapping."
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The `payload info` options."""
    p.add_argument("model", type=Path, help="the .tflite file")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")


def main(args: argparse.Namespace) -> int:
    """Print the model summary (text or JSON)."""
    from payload.errors import not_a_model_file
    from payload.model.reader import load_model
    from payload.model.summary import format_text, summarize

    path: Path = args.model
    if not path.is_file():
        raise not_a_model_file(path)
    summary = summarize(load_model(path, validate=False))  # describe even what numpy can't run
    if args.json:
        print(json.dumps({"model": str(path), **summary.to_dict()}, indent=2))
    else:
        print(format_text(summary, str(path)))
    return 0
