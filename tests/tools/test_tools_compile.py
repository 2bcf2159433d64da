"""The edgetpu_compiler step: a clear message without the compiler, a working call with one."""

from __future__ import annotations

import argparse
import os
import stat

from tools.model import compile as edgetpu_compile


def _args(model, compiler=None):
    return argparse.Namespace(model=model, compiler=compiler)


def test_without_compiler_prints_install_instructions(tmp_path, monkeypatch, capsys):
    model = tmp_path / "m.tflite"
    model.write_bytes(b"TFL3")
    monkeypatch.setenv("PATH", str(tmp_path))  # no edgetpu_compiler here
    assert edgetpu_compile.main(_args(model)) == 2
    out = capsys.readouterr().out
    assert "edgetpu_compiler is not on PATH" in out and "apt-get install edgetpu-compiler" in out
    assert "x86-64" in out


def test_missing_model_is_a_one_line_error(tmp_path, capsys):
    assert edgetpu_compile.main(_args(tmp_path / "nope.tflite")) == 2
    assert "no such .tflite" in capsys.readouterr().out


def _fake_compiler(tmp_path, body):
    exe = tmp_path / "edgetpu_compiler"
    exe.write_text("#!/bin/sh\n" + body)
    exe.chmod(exe.stat().st_mode | stat.S_IEXEC)
    return exe


def test_runs_the_compiler_and_finds_the_twin(tmp_path, monkeypatch, capsys):
    model = tmp_path / "landing_unet.tflite"
    model.write_bytes(b"TFL3")
    # A stand-in that behaves like the real one: -s -o DIR MODEL -> DIR/<stem>_edgetpu.tflite
    _fake_compiler(
        tmp_path,
        'echo "Edge TPU Compiler version 16"; cp "$4" "$3/$(basename "$4" .tflite)_edgetpu.tflite"\n',
    )
    monkeypatch.setenv("PATH", str(tmp_path) + os.pathsep + os.environ["PATH"])
    assert edgetpu_compile.main(_args(model)) == 0
    assert (tmp_path / "landing_unet_edgetpu.tflite").read_bytes() == b"TFL3"
    assert "Edge TPU Compiler" in capsys.readouterr().out


def test_a_failing_compiler_is_reported(tmp_path, capsys):
    model = tmp_path / "m.tflite"
    model.write_bytes(b"TFL3")
    exe = _fake_compiler(tmp_path, 'echo "Model not quantized" >&2; exit 1\n')
    assert edgetpu_compile.main(_args(model, str(exe))) == 1
    assert "Model not quantized" in capsys.readouterr().out
