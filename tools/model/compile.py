"""Compile a full-integer .tflite for the Edge TPU with Coral's `edgetpu_compiler`.

`python -m tools.model compile models/landing_unet.tflite` writes `landing_unet_edgetpu.tflite` (and
the compiler's `.log`) beside the CPU model, where the runtime's edgetpu backend looks for it. The
compiler is an x86-64 Debian/Ubuntu package from Coral's own apt repository; when it is not on
PATH this prints how to install it and exits 2.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
from pathlib import Path

COMPILER = "edgetpu_compiler"
INSTALL_HELP = """\
edgetpu_compiler is not on PATH. It is distributed only as an x86-64 Debian package from Coral's
apt repository (no PyPI wheel, no ARM build). On an x86-64 Debian/Ubuntu machine:

  curl https://packages.cloud.google.com/apt/doc/apt-key.gpg \\
    | sudo gpg --dearmor -o /usr/share/keyrings/coral.gpg
  echo "deb [signed-by=/usr/share/keyrings/coral.gpg] https://packages.cloud.google.com/apt \\
    coral-edgetpu-stable main" | sudo tee /etc/apt/sources.list.d/coral-edgetpu.list
  sudo apt-get update && sudo apt-get install edgetpu-compiler

then rerun this command (or run `edgetpu_compiler -s -o DIR MODEL.tflite` yourself and put the
*_edgetpu.tflite beside the CPU model). Elsewhere, use Docker with an x86-64 Debian image."""


def compiled_path(model: Path) -> Path:
    """Where the compiler writes the Edge TPU twin of `model` (and where the runtime looks)."""
    return model.with_name(model.stem + "_edgetpu.tflite")


def compile_command(compiler: str, model: Path, out_dir: Path) -> list[str]:
    """The compiler invocation: `-s` prints the op mapping table, `-o` the output folder."""
    return [compiler, "-s", "-o", str(out_dir), str(model)]


def compile_model(model: Path, compiler: str | None = None, timeout_s: float = 600.0) -> Path:
    """Run the compiler; returns the compiled model path. RuntimeError with its output if it fails."""
    exe = compiler or shutil.which(COMPILER)
    if exe is None:
        raise FileNotFoundError(INSTALL_HELP)
    result = subprocess.run(
        compile_command(exe, model, model.parent),
        capture_output=True,
        text=True,
        timeout=timeout_s,
        check=False,
    )
    print(result.stdout, end="")
    out = compiled_path(model)
    if result.returncode != 0 or not out.is_file():
        raise RuntimeError(
            f"{exe} failed (exit {result.returncode}): {result.stderr.strip() or result.stdout[-500:]}"
        )
    return out


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("model", type=Path, help="full-integer CPU model, e.g. models/landing_unet.tflite")
    p.add_argument("--compiler", help=f"path of {COMPILER} (default: found on PATH)")


def main(args: argparse.Namespace) -> int:
    if not args.model.is_file() or args.model.suffix != ".tflite":
        print(f"compile: error: {args.model}: no such .tflite file")
        return 2
    try:
        out = compile_model(args.model, args.compiler)
    except FileNotFoundError as exc:
        print(f"compile: error: {exc}")
        return 2
    except (RuntimeError, subprocess.TimeoutExpired) as exc:
        print(f"compile: error: {exc}")
        return 1
    print(f"wrote {out}; the runtime's edgetpu backend loads it beside {args.model.name}")
    return 0
