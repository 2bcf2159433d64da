"""`python -m tools.model build|train|convert|compile ...` (each with --help)."""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys

VERBS = {
    "build": "build presets; report params, MACs and the Edge TPU mapping",
    "train": "train a U-Net on a data set directory (resumable)",
    "convert": "full-integer .tflite + .json from a .keras model, with checks",
    "compile": "run edgetpu_compiler to make the *_edgetpu.tflite twin",
}


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m tools.model", description=__doc__)
    sub = p.add_subparsers(dest="verb", required=True)
    for verb, help_text in VERBS.items():
        module = importlib.import_module(f"tools.model.{verb}")
        sp = sub.add_parser(
            verb,
            help=help_text,
            description=module.__doc__,
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        module.add_arguments(sp)
        sp.set_defaults(func=module.main)
    return p


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")  # keep TensorFlow's start-up chatter out of reports
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    args = parser().parse_args(argv)
    args.argv = argv[1:]
    return int(args.func(args) or 0)


if __name__ == "__main__":
    raise SystemExit(main())
