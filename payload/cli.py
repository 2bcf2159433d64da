"""The `payload` command line: one subcommand module per verb, errors as one line and exit 2."""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys

from payload import __version__
from payload.errors import PayloadError

# subcommand name -> module in payload.commands exposing `register(subparsers)`.
COMMANDS = ("info", "infer", "replay", "validate", "run", "config", "bench")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="payload", description="Onboard landing-site identification for multirotors."
    )
    parser.add_argument("--version", action="version", version=f"payload {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv: debug)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"payload.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"payload.commands.{name}":
                continue  # verb not built yet in this checkout
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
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
