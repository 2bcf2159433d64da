"""`payload config`: print the commented default configuration, or check a file."""

from __future__ import annotations

import argparse

from payload.config import default_toml, load_config, parse_override

DESCRIPTION = "Print the commented default TOML, or validate a config file."


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The `payload config` options."""
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--default", action="store_true", help="print the commented default configuration")
    g.add_argument("--check", metavar="FILE", help="validate FILE (with any --set overrides) and report")
    p.add_argument(
        "--set",
        metavar="SECTION.KEY=VALUE",
        action="append",
        default=[],
        help="override one key (repeatable); checked with --check",
    )


def main(args: argparse.Namespace) -> int:
    """Print the default configuration, or load and check a file."""
    if args.default:
        print(default_toml(), end="")
        return 0
    from payload.mavlink.connection import parse_connection

    cfg = load_config(args.check, [parse_override(s) for s in args.set])
    if cfg.mavlink.connection:
        parse_connection(cfg.mavlink.connection)
    print(f"{args.check}: ok")
    return 0
