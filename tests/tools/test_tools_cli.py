"""`python -m tools.model VERB --help` works for every verb, without TensorFlow."""

from __future__ import annotations

import pytest

from tools.model.__main__ import VERBS, main


@pytest.mark.parametrize("verb", list(VERBS))
def test_every_verb_has_help(verb, capsys):
    with pytest.raises(SystemExit) as exc:
        main([verb, "--help"])
    assert exc.value.code == 0
    assert f"python -m tools.model {verb}" in capsys.readouterr().out


def test_unknown_preset_is_a_clear_error(capsys):
    assert main(["build", "nope", "--no-edgetpu"]) == 2
    assert "unknown preset nope" in capsys.readouterr().out


def test_build_without_edgetpu_reports_params_and_macs(capsys):
    pytest.importorskip("tensorflow")
    assert main(["build", "3stage", "--size", "64", "64", "--no-edgetpu"]) == 0
    out = capsys.readouterr().out
    assert "72,082" in out and "0.034" in out  # params do not depend on size; MACs scale with pixels
