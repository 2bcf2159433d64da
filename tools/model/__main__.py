"""`python -m tools.model build|train|convert|compile|warmstart|average|accuracy ...` (each with --help)."""

from __future__ import annotations

import argparse
import logging
import os
import sys

from payload.verbs import add_verbs

VERBS = {
    "build": "build presets; report params, MACs and the Edge TPU mapping",
    "train": "train a U-Net on a data set directory (resumable)",
    "convert": "full-integer .tflite + .json from a .keras model, with checks",
    "compile": "run edgetpu_compiler to make the *_edgetpu.tflite twin",
    "warmstart": "a .keras model with the float weights of a full-integer .tflite (to fine-tune it)",
    "average": "the weight average of two .keras models of one run (a fine-tune and its start)",
    "accuracy": "a converted model's pixel accuracy on each data set's test split",
}


def parser(argv: list[str]) -> argparse.ArgumentParser:
    """The parser; only the verb `argv` runs is imported (the `payload.verbs` convention)."""
    p = argparse.ArgumentParser(prog="python -m tools.model", description=__doc__)
    sub = p.add_subparsers(dest="verb", required=True)
    add_verbs(sub, VERBS, "tools.model", argv, formatter_class=argparse.RawDescriptionHelpFormatter)
    return p


def main(argv: list[str] | None = None) -> int:
    """Run `python -m tools.model ARGV`; the verb's exit status."""
    argv = sys.argv[1:] if argv is None else argv
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")  # keep TensorFlow's start-up chatter out of reports
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    args = parser(argv).parse_args(argv)
    args.argv = argv[1:]
    return int(args.func(args) or 0)


if __name__ == "__main__":
    raise SystemExit(main())
