"""`python -m tools.sim {fly,bench,summary,view,profile}`: fly real SITL autopilots over a rendered scene with
the real `payload run` in the loop, and land where payload says (see docs/sim.md)."""

from __future__ import annotations

import argparse
import logging
import signal
import sys

from payload.verbs import add_verbs

from .commands.common import PROG

# verb -> one-line help; each is a module of tools.sim.commands (`add_arguments`, `main`; see verbs.py).
VERBS = {
    "fly": "fly one scenario (payload run, and with --control the control run)",
    "bench": "many seeds, payload and control runs, aggregate report",
    "summary": "one aggregate (JSON or a markdown table) over several reports",
    "view": "what payload sees and decides at one pose over a scene (no SITL)",
    "profile": "how a model judges a scene height by height over the start points (no SITL)",
}


def build_parser(argv: list[str]) -> argparse.ArgumentParser:
    """The parser; only the verb `argv` runs is imported (the `payload.verbs` convention)."""
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    add_verbs(sub, VERBS, "tools.sim.commands", argv)
    return parser


def stop_on_terminate() -> None:
    """SIGTERM and SIGHUP end the harness like Ctrl-C does (SystemExit through every `finally`, then
    atexit), so SITL and `payload run` are stopped with it: the default action would kill only the
    harness and leave them running (a job manager, a CI timeout or a closed terminal sends these)."""

    def _exit(signum: int, _frame: object) -> None:
        raise SystemExit(128 + signum)

    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, _exit)


def main(argv: list[str] | None = None) -> int:
    """Run `python -m tools.sim ARGV`: 0 all flown, 1 a flight failed, 2 with one line on bad input."""
    argv = sys.argv[1:] if argv is None else argv
    stop_on_terminate()
    args = build_parser(argv).parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if getattr(args, "verbose", False) else logging.WARNING,
        format="%(asctime)s %(name)s: %(message)s",
    )
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
