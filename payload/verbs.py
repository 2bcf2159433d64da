"""One convention for verb-style command lines: `payload VERB` and `python -m tools.{model,dataset,sim} VERB`.

The entry point holds the table verb -> one-line help. Each verb is a module with `add_arguments(parser)`
and `main(args) -> int`; its `DESCRIPTION` (or, without one, its docstring) is the verb's --help text.
Only the module of the verb being run is imported, so `payload config` loads neither numpy nor OpenCV
and `python -m tools.model build --help` does not load TensorFlow.
"""

from __future__ import annotations

import argparse
import importlib
from collections.abc import Mapping, Sequence


def chosen_verb(argv: Sequence[str], verbs: Mapping[str, str]) -> str | None:
    """The verb `argv` runs: its first word that names one (None for `--help`, `--version`, nothing)."""
    return next((a for a in argv if a in verbs), None)


def add_verbs(
    sub: argparse._SubParsersAction,
    verbs: Mapping[str, str],
    package: str,
    argv: Sequence[str],
    formatter_class: type[argparse.HelpFormatter] = argparse.HelpFormatter,
) -> None:
    """One subparser per verb; only the chosen verb's module `package.VERB` is imported and given options."""
    verb = chosen_verb(argv, verbs)
    for name, help_text in verbs.items():
        if name != verb:
            sub.add_parser(name, help=help_text)  # listed in --help; never parsed
            continue
        module = importlib.import_module(f"{package}.{name}")
        p = sub.add_parser(
            name,
            help=help_text,
            description=getattr(module, "DESCRIPTION", module.__doc__),
            formatter_class=formatter_class,
        )
        module.add_arguments(p)
        p.set_defaults(func=module.main)
