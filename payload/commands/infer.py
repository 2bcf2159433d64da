"""`payload infer MODEL --input IN.npy --output OUT.npz`: one tensor through one backend, raw outputs saved.

For debugging and cross-checking backends: the input must already be the model's input tensor
(dtype and shape, batch dim optional); every output is saved raw under its tensor name.
"""

from __future__ import annotations

import argparse
import zipfile
from pathlib import Path

import numpy as np

from payload.errors import InputError
from payload.model.backends import KINDS, RESOLVERS

DESCRIPTION = (
    "Run one .npy input tensor (the model's input dtype and shape; batch dim optional) and save every"
    " output tensor, raw, under its tensor name in an .npz."
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The `payload infer` options."""
    p.add_argument("model", type=Path, help="the .tflite file")
    p.add_argument("--input", "-i", type=Path, required=True, help="input tensor (.npy)")
    p.add_argument("--output", "-o", type=Path, required=True, help="where to save the outputs (.npz)")
    p.add_argument("--backend", "-b", choices=KINDS, default="auto", help="inference backend (default auto)")
    p.add_argument("--threads", type=int, default=2, help="CPU threads for LiteRT (default 2)")
    p.add_argument("--device", default="", help='Edge TPU device, e.g. "usb:0" (default: first found)')
    p.add_argument(
        "--resolver", choices=RESOLVERS, default="default",
        help="LiteRT kernels: default (XNNPACK), ref (reference kernels), builtin (no XNNPACK)",
    )  # fmt: skip


def load_input(path: Path) -> np.ndarray:
    """The array in a .npy file; InputError for a missing, unreadable or pickled file."""
    if not path.is_file():
        raise InputError(f"input {path}: no such file")
    try:
        value = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise InputError(f"input {path}: not a readable .npy array ({exc})") from None
    if not isinstance(value, np.ndarray):
        raise InputError(f"input {path}: holds several arrays; give one tensor as a .npy file")
    return value


def main(args: argparse.Namespace) -> int:
    """Run the input through the backend, save the outputs, print what ran."""
    from payload.model.backends import open_backend

    if args.threads < 1:
        raise InputError(f"--threads must be >= 1, got {args.threads}")
    frame = load_input(args.input)
    with open_backend(
        args.model, args.backend, threads=args.threads, device=args.device, resolver=args.resolver
    ) as backend:
        result = backend.infer(frame)
        detail = backend.detail or backend.name
        notes = list(getattr(backend, "notes", None) or [])
    try:
        with args.output.open("wb") as f:
            np.savez(f, **result.outputs)
    except (OSError, zipfile.LargeZipFile) as exc:
        raise InputError(f"output {args.output}: cannot write ({exc})") from None
    for note in notes:
        print(f"note: {note}")
    print(f"backend: {detail}")
    print(f"invoke: {result.invoke_ms:.2f} ms")
    for name, value in result.outputs.items():
        print(f"output {name}: {value.dtype.name}{list(value.shape)}")
    print(f"saved {len(result.outputs)} output(s) to {args.output}")
    return 0
