"""Child processes that always stop: own process group, SIGTERM then SIGKILL, registered for atexit.

Also free-port selection for SITL instances (every port of the instance must bind on 127.0.0.1).
"""

from __future__ import annotations

import atexit
import contextlib
import os
import random
import signal
import socket
import subprocess
import time
from pathlib import Path

_LIVE: set[subprocess.Popen] = set()


def stop(proc: subprocess.Popen, timeout_s: float = 5.0) -> int | None:
    """SIGTERM the process group, SIGKILL it after `timeout_s`; returns the exit code."""
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(5.0)
    else:  # the leader is gone; children of its group may not be
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, signal.SIGKILL)
    _LIVE.discard(proc)
    return proc.returncode


def _stop_all() -> None:
    for proc in list(_LIVE):
        stop(proc, 2.0)


atexit.register(_stop_all)


def spawn(
    cmd: list[str], *, cwd: Path, log_path: Path, env: dict[str, str] | None = None, nice: int = 0
) -> subprocess.Popen:
    """Start `cmd` in its own session (process group) with stdout+stderr to `log_path`."""
    log = open(log_path, "wb")  # noqa: SIM115 - owned by the child for its lifetime
    try:
        proc = subprocess.Popen(
            cmd,
            cwd=cwd,
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=env,
            start_new_session=True,
            preexec_fn=(lambda: os.nice(nice)) if nice else None,
        )
    finally:
        log.close()
    _LIVE.add(proc)
    return proc


def port_free(port: int, kind: int = socket.SOCK_STREAM) -> bool:
    """True if 127.0.0.1:port binds now (TCP or UDP)."""
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_port() -> int:
    """An ephemeral TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def pick_instance(ports_of, *, first: int = 1, last: int = 200, rng: random.Random | None = None) -> int:
    """An instance number whose ports (`ports_of(n)` -> [(port, socket kind)]) all bind now.

    Starts at a random instance so that parallel harnesses rarely try the same one first.
    """
    rng = rng or random.Random(os.getpid() ^ time.monotonic_ns())
    order = list(range(first, last + 1))
    start = rng.randrange(len(order))
    for n in order[start:] + order[:start]:
        if all(port_free(p, k) for p, k in ports_of(n)):
            return n
    raise RuntimeError(f"no free SITL instance in {first}..{last}")
