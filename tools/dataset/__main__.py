"""`python -m tools.dataset {build,ortho,realval,label,sites,videos,sample}`: landing-site data sets
(procedural terrain, surveys, hand-labelled real imagery) and validation flights."""

from __future__ import annotations

import argparse
import sys

from payload.verbs import add_verbs

from .commands.common import HELP_FORMAT, PROG

# verb -> one-line help; each is a module of tools.dataset.commands (`add_arguments`, `main`; see verbs.py).
VERBS = {
    "build": "render an image/mask data set (no survey: the procedural terrain)",
    "ortho": "render an image/mask data set from hand-labelled real orthophotos (label JSON files)",
    "realval": "render the real-imagery validation flights (one per labelled site) + manifest.csv",
    "label": "write labelled survey points (npz)",
    "sites": "pick N safe and N unsafe validation sites",
    "videos": "render validation flights holding a site at the image centre",
    "sample": "render the bundled sample flight (payload/data/sample.mp4 + .json)",
}


def make_parser(argv: list[str]) -> argparse.ArgumentParser:
    """The parser; only the verb `argv` runs is imported (the `payload.verbs` convention)."""
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__, formatter_class=HELP_FORMAT)
    sub = parser.add_subparsers(dest="command", required=True)
    add_verbs(sub, VERBS, "tools.dataset.commands", argv, formatter_class=HELP_FORMAT)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run `python -m tools.dataset ARGV`; 2 with one line on stderr for bad input."""
    argv = sys.argv[1:] if argv is None else argv
    args = make_parser(argv).parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, OSError) as exc:
        print(f"{PROG} {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
