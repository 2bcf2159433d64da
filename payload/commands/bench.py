"""`payload bench [SUITE] [ARGS...]`: run a benchmark from the source checkout's benchmarks/ folder.

SUITE is a module of benchmarks/ (default `inference`); the remaining arguments go to it, e.g.
`payload bench inference --repeats 5 --markdown`. Benchmarks are not shipped in the wheel.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from payload.errors import InputError
from payload.paths import PACKAGE_DIR

CHECKOUT = PACKAGE_DIR.parent


DESCRIPTION = (
    "Run benchmarks/<SUITE>.py from the source checkout; extra arguments go to it (see `payload bench"
    " SUITE --help`)."
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The `payload bench` options."""
    p.add_argument("suite", nargs="?", default="inference", help="benchmark module (default inference)")
    p.add_argument("suite_args", nargs=argparse.REMAINDER, help="arguments for the benchmark")


def load_suite(name: str):
    """The `benchmarks.<name>` module, importable from the checkout beside the package."""
    if not name.isidentifier():
        raise InputError(f"benchmark {name!r}: not a module name")
    if not (CHECKOUT / "benchmarks" / f"{name}.py").is_file():
        available = sorted(
            p.stem for p in (CHECKOUT / "benchmarks").glob("*.py") if not p.stem.startswith("_")
        )
        hint = f"available: {', '.join(available)}" if available else "run from a source checkout"
        raise InputError(f"benchmark {name!r} not found in {CHECKOUT / 'benchmarks'} ({hint})")
    if str(CHECKOUT) not in sys.path:
        sys.path.insert(0, str(CHECKOUT))
    return importlib.import_module(f"benchmarks.{name}")


def main(args: argparse.Namespace) -> int:
    """Run the chosen benchmark suite with the remaining arguments."""
    suite = load_suite(args.suite)
    return int(suite.main(list(args.suite_args)) or 0)
