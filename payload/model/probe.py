"""Try a native backend in a child process first, so that a crash there cannot take this one down.

LiteRT and the Coral runtime are native code: a segfault or an abort in them (a libedgetpu built
for another TensorFlow, LiteRT's CPU detection under qemu, a wedged device) kills the process
that loaded them, where an ordinary error could have been caught and the next backend tried.
`probe` opens the backend in a fresh interpreter and runs one all-zero frame through it; a
crash, a hang past the time limit or an error there becomes `BackendUnavailable` (or the
child's `ModelError`) here, naming how it failed. Only then does the caller open it in its own
process. `python -m payload.model.probe KIND MODEL` runs the child side by hand.
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
from pathlib import Path

from payload.errors import BackendUnavailable, ModelError, PayloadError

PROBE_TIMEOUT_S = 120.0  # a Pi opens and runs the 512x512 U-Net in about a second; qemu takes far longer
EXIT_ERROR = 3  # the child's exit status for an ordinary error, reported as one JSON line on stdout
PACKAGE_ROOT = Path(__file__).resolve().parents[2]  # the folder holding this `payload` package


def signal_name(returncode: int) -> str:
    """`SIGSEGV` for -11 (a child killed by a signal); `exit status N` otherwise."""
    if returncode < 0:
        try:
            return signal.Signals(-returncode).name
        except ValueError:
            return f"signal {-returncode}"
    return f"exit status {returncode}"


def child_command(path: Path, kind: str, threads: int, device: str, resolver: str) -> list[str]:
    """The child's command line: this interpreter, this very `payload` package first on its path."""
    code = (
        f"import sys; sys.path.insert(0, {str(PACKAGE_ROOT)!r}); "
        "from payload.model.probe import main; sys.exit(main())"
    )
    return [sys.executable, "-c", code, kind, str(path), "--threads", str(threads),
            "--device", device, "--resolver", resolver]  # fmt: skip


def probe(
    path: Path,
    kind: str,
    *,
    threads: int = 2,
    device: str = "",
    resolver: str = "default",
    timeout_s: float | None = None,
) -> None:
    """Open `kind` on `path` and run one frame in a child; raise what went wrong there, if anything."""
    timeout_s = PROBE_TIMEOUT_S if timeout_s is None else timeout_s
    try:
        r = subprocess.run(
            child_command(path, kind, threads, device, resolver),
            capture_output=True, text=True, timeout=timeout_s, stdin=subprocess.DEVNULL,
        )  # fmt: skip
    except subprocess.TimeoutExpired:
        raise BackendUnavailable(
            f"{kind} did not open and run one frame within {timeout_s:g} s (probed in a child process)"
        ) from None
    if r.returncode == 0:
        return
    if r.returncode == EXIT_ERROR:
        for line in reversed(r.stdout.splitlines()):
            try:
                err = json.loads(line)
            except ValueError:
                continue
            cls = ModelError if err.get("type") == "ModelError" else BackendUnavailable
            raise cls(str(err.get("message", "")))
    last = next((ln.strip() for ln in reversed(r.stderr.splitlines()) if ln.strip()), "")
    how = "crashed" if r.returncode < 0 else "failed"
    raise BackendUnavailable(
        f"{kind} {how} ({signal_name(r.returncode)}) while opening it and running one frame in a child "
        "process, so it is not used in this one" + (f" (last stderr line: {last[:200]})" if last else "")
    )


def run_one_frame(path: Path, kind: str, threads: int, device: str, resolver: str) -> None:
    """The child's work: open the backend here, invoke it once on zeros, close it."""
    import numpy as np

    from payload.model.backends import open_backend

    with open_backend(path, kind, threads, device, resolver=resolver, probe=False) as backend:
        backend.infer(np.zeros(backend.input.shape, backend.input.dtype))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m payload.model.probe", description=__doc__.split("\n")[0])
    p.add_argument("kind", choices=("edgetpu", "litert", "numpy"))
    p.add_argument("model", type=Path)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--device", default="")
    p.add_argument("--resolver", default="default")
    args = p.parse_args(argv)
    try:
        run_one_frame(args.model, args.kind, args.threads, args.device, args.resolver)
    except PayloadError as exc:
        print(json.dumps({"type": type(exc).__name__, "message": str(exc)}))
        return EXIT_ERROR
    return 0


if __name__ == "__main__":
    sys.exit(main())
