"""The `payload` command line: one subcommand module per verb, errors as one line and exit 2."""

from __future__ import annotations

import argparse
import logging
import os
import sys

from payload import __version__
from payload.errors import PayloadError
from payload.verbs import add_verbs

# subcommand -> one-line help; each is a module of payload.commands (`add_arguments`, `main`; see verbs.py).
COMMANDS = {
    "info": "describe a .tflite model (tensors, ops, MACs, Edge TPU compatibility)",
    "infer": "run one input tensor through a backend and save the raw outputs",
    "replay": "run the landing-site pipeline on a recorded video",
    "validate": "accuracy of the site verdict on labelled videos (the paper's V1/V2)",
    "run": "run the live service (camera in, MAVLink LANDING_TARGET out)",
    "config": "print the default configuration or check a config file",
    "bench": "run a benchmark (default: inference backends on the paper U-Net)",
}


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The `payload` parser; only the command `argv` runs is imported (all are listed in --help)."""
    parser = argparse.ArgumentParser(
        prog="payload", description="Onboard landing-site identification for multirotors."
    )
    parser.add_argument("--version", action="version", version=f"payload {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv: debug)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    add_verbs(sub, COMMANDS, "payload.commands", sys.argv[1:] if argv is None else argv)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run `payload ARGV`; the exit status (2 with one line on stderr for any PayloadError)."""
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except PayloadError as exc:
        print(f"payload {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"payload {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0
    except Exception as exc:  # last resort: one line, traceback only on request
        if os.environ.get("PAYLOAD_DEBUG"):
            raise
        print(
            f"payload {args.command}: internal error: {type(exc).__name__}: {exc} "
            "(set PAYLOAD_DEBUG=1 for a traceback and please report it)",
            file=sys.stderr,
        )
        return 1
