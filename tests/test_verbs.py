"""Every verb command line has one shape (payload/verbs.py): a verb table at the entry point and one
module per verb with `add_arguments(parser)` and `main(args)`."""

from __future__ import annotations

import importlib
import pkgutil

import pytest

# entry point module, its verb table, the package of its verb modules
ENTRY_POINTS = [
    ("payload.cli", "COMMANDS", "payload.commands"),
    ("tools.model.__main__", "VERBS", "tools.model"),
    ("tools.dataset.__main__", "VERBS", "tools.dataset.commands"),
    ("tools.sim.__main__", "VERBS", "tools.sim.commands"),
]
# packages that hold verbs and nothing else but their shared helpers
VERBS_ONLY = {"payload.commands", "tools.dataset.commands", "tools.sim.commands"}


@pytest.mark.parametrize("entry,table,package", ENTRY_POINTS)
def test_every_verb_is_a_module_with_add_arguments_and_main(entry, table, package):
    verbs = getattr(importlib.import_module(entry), table)
    assert verbs and all(isinstance(h, str) and h for h in verbs.values())
    for verb in verbs:
        module = importlib.import_module(f"{package}.{verb}")
        assert callable(module.add_arguments) and callable(module.main), module.__name__
    if package in VERBS_ONLY:
        found = {m.name for m in pkgutil.iter_modules(importlib.import_module(package).__path__)}
        assert found - {"common"} == set(verbs)  # no verb module left out of the table
