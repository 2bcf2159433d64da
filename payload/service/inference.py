"""Inference in an isolated worker process with a watchdog, restarts with back-off, and CPU fallback.

libedgetpu can abort its whole process on a USB error, and an invoke can hang. The backend therefore
lives in a child process (multiprocessing "spawn": no inherited threads or sockets); the supervisor
sends it one model input at a time over a pipe and waits at most `watchdog_s` for the answer (or 3x the
worker's warm-up invoke when that is longer, so a slow CPU fallback is not killed for being slow). A crash,
a hang or a failed open kills the child and starts a new one after a back-off; after `max_restarts`
consecutive failures the supervisor moves on to the next backend of its list (the CPU ones).
All supervisor methods block: call them from an executor thread, never the event loop.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import multiprocessing as mp
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from payload.model.backend import Backend, InferenceResult, TensorSpec

log = logging.getLogger(__name__)

WARMUP_FACTOR = 3.0  # the watchdog is at least this many warm-up invokes long


class BackendRecipe(Protocol):
    """A picklable description of a backend; `open()` runs in the worker process."""

    label: str

    def open(self) -> Backend: ...


@dataclass(frozen=True)
class BackendSpec:
    """`payload.model.backends.open_backend` arguments, opened inside the worker."""

    model_path: str
    kind: str = "auto"
    threads: int = 2
    device: str = ""

    @property
    def label(self) -> str:
        return self.kind

    def open(self) -> Backend:
        from payload.model.backends import open_backend

        return open_backend(self.model_path, self.kind, self.threads, self.device)

    def cpu_fallbacks(self) -> list[BackendSpec]:
        """What to fall back to after repeated failures: litert, else numpy (what is not already used)."""
        order = {"auto": ["litert", "numpy"], "edgetpu": ["litert", "numpy"], "litert": ["numpy"]}
        return [dataclasses.replace(self, kind=k) for k in order.get(self.kind, [])]


def _worker_main(recipe: BackendRecipe, conn: Any) -> None:
    """Child process: open the backend, then answer one input per request until told to stop."""
    # the parent decides when we stop (a SIGTERM to the whole process group, as systemd and
    # `timeout` send, must not look like a crash); a dead parent closes the pipe, which ends us
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    try:
        backend = recipe.open()
    except BaseException as exc:
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
        return
    try:  # one warm-up invoke: first-call costs, and a measure of how long an invoke takes here
        t0 = time.perf_counter()
        res = backend.infer(np.zeros(backend.input.shape, backend.input.dtype))
        warm_s = time.perf_counter() - t0
    except Exception as exc:
        conn.send(("error", f"warm-up invoke failed: {type(exc).__name__}: {exc}"))
        return
    out_spec = _compact_output(backend, res)
    conn.send(("ready", backend.name, backend.input, warm_s, out_spec))
    while True:
        try:
            item = conn.recv()
        except (EOFError, OSError):
            break
        if item is None:
            break
        try:
            res = backend.infer(item)
            if out_spec is not None:  # the raw first output (often uint8): 4x less to pickle than floats
                conn.send(("raw", res.outputs[out_spec.name], res.invoke_ms))
            else:
                conn.send(("ok", InferenceResult({}, res.probabilities, res.invoke_ms)))
        except Exception as exc:
            conn.send(("fail", f"{type(exc).__name__}: {exc}"))
    backend.close()


def _compact_output(backend: Backend, res: InferenceResult) -> TensorSpec | None:
    """The first output's spec when the probabilities are exactly its dequantized values, else None."""
    from payload.model.backends import probabilities

    specs = getattr(backend, "outputs", None)
    if not specs or specs[0].name not in res.outputs:
        return None
    try:
        same = np.array_equal(probabilities(specs[0], res.outputs[specs[0].name]), res.probabilities)
    except Exception:
        return None
    return specs[0] if same else None


class InferenceSupervisor:
    """Keeps one worker alive for the current backend and runs inputs through it."""

    def __init__(
        self,
        recipes: list[Any],
        *,
        watchdog_s: float = 5.0,
        max_restarts: int = 3,
        start_timeout_s: float = 60.0,
        backoff_s: tuple[float, float] = (0.5, 8.0),
        on_event: Callable[[str, str], None] | None = None,
    ) -> None:
        if not recipes:
            raise ValueError("need at least one backend recipe")
        self.recipes = recipes
        self.level = 0  # index into recipes
        self.watchdog_s = watchdog_s
        self.invoke_timeout_s = watchdog_s
        self.max_restarts = max_restarts
        self.start_timeout_s = start_timeout_s
        self.backoff_s = backoff_s
        self.on_event = on_event or (lambda kind, detail: None)
        self.failures = 0  # consecutive, on the current recipe
        self.restarts = 0  # total
        self.generation = 0  # bumps whenever a new worker becomes ready
        self.backend_name = ""
        self.input: TensorSpec | None = None
        self._ctx = mp.get_context("spawn")
        self._proc: Any = None
        self._conn: Any = None
        self._closed = threading.Event()
        self._delay = backoff_s[0]
        self._retry_at = 0.0
        self._timed_out = False
        self._out_spec: TensorSpec | None = None

    @property
    def recipe(self) -> Any:
        return self.recipes[self.level]

    @property
    def running(self) -> bool:
        return self._proc is not None and self._proc.is_alive()

    # worker lifecycle -------------------------------------------------------------------------
    def ensure(self) -> bool:
        """A ready worker exists (starting one, after any back-off, if needed); False if not now."""
        if self._closed.is_set():
            return False
        if self.running and self._conn is not None:
            return True
        wait = self._retry_at - time.monotonic()
        if wait > 0 and self._closed.wait(wait):
            return False
        parent, child = self._ctx.Pipe()
        proc = self._ctx.Process(
            target=_worker_main,
            args=(self.recipe, child),
            daemon=True,
            name=f"payload-infer-{self.recipe.label}",
        )
        try:
            proc.start()
        except Exception as exc:
            self._failed(f"cannot start the worker: {exc}")
            return False
        child.close()
        self._proc, self._conn = proc, parent
        reply = self._wait(self.start_timeout_s)
        if reply is None or reply[0] != "ready":
            why = "timed out opening the backend" if reply is None else reply[1]
            self._kill()
            self._failed(f"backend {self.recipe.label} did not open: {why}")
            return False
        _, self.backend_name, self.input, warm_s, self._out_spec = reply
        # a slow CPU fallback must not trip a watchdog sized for the Edge TPU
        self.invoke_timeout_s = max(self.watchdog_s, WARMUP_FACTOR * warm_s)
        self.generation += 1
        self.on_event(
            "ready",
            f"backend {self.backend_name} ready (pid {proc.pid}, warm-up invoke "
            f"{warm_s * 1e3:.0f} ms, watchdog {self.invoke_timeout_s:g} s)",
        )
        return True

    def _wait(self, timeout: float) -> tuple | None:
        """The worker's next reply, or None; `self._timed_out` tells a timeout from a dead worker."""
        self._timed_out = False
        conn, proc = self._conn, self._proc
        if conn is None or proc is None:
            return None
        end = time.monotonic() + timeout
        while True:
            left = end - time.monotonic()
            if self._closed.is_set():
                return None
            if left <= 0:
                self._timed_out = True
                return None
            try:
                if conn.poll(min(left, 0.25)):
                    return conn.recv()
            except (EOFError, OSError):
                return None  # the worker closed its end: it is exiting
            if not proc.is_alive():
                try:  # it may have answered just before exiting
                    return conn.recv() if conn.poll(0) else None
                except (EOFError, OSError):
                    return None

    def _kill(self) -> None:
        proc, conn = self._proc, self._conn
        self._proc = self._conn = None
        if conn is not None:
            conn.close()
        if proc is not None:
            if proc.is_alive():
                proc.kill()
            proc.join(1.0)

    def _failed(self, why: str) -> None:
        self.failures += 1
        self.restarts += 1
        if self.failures >= self.max_restarts and self.level + 1 < len(self.recipes):
            old = self.recipe.label
            self.level += 1
            self.failures = 0
            self._delay = self.backoff_s[0]
            self._retry_at = 0.0
            self.on_event(
                "fallback",
                f"{why}; {self.max_restarts} failures on {old}: falling back to {self.recipe.label}",
            )
            return
        self._retry_at = time.monotonic() + self._delay
        self.on_event("restart", f"{why}; restarting in {self._delay:.1f} s")
        self._delay = min(self._delay * 2, self.backoff_s[1])

    # inference --------------------------------------------------------------------------------
    def infer(self, model_input: Any) -> InferenceResult | None:
        """Run one input; None when the worker crashed, hung (killed by the watchdog) or failed."""
        if not self.ensure():
            return None
        try:
            self._conn.send(model_input)
        except (OSError, EOFError, BrokenPipeError) as exc:
            self._kill()
            self._failed(f"worker pipe broke: {exc}")
            return None
        reply = self._wait(self.invoke_timeout_s)
        if self._closed.is_set():
            return None
        if reply is None:
            stuck = self._timed_out
            proc = self._proc
            self._kill()
            why = (
                f"invoke stuck > {self.invoke_timeout_s:g} s (watchdog)"
                if stuck
                else f"worker died (exit {proc.exitcode if proc else None})"
            )
            self._failed(why)
            return None
        if reply[0] in ("ok", "raw"):
            self.failures = 0
            self._delay = self.backoff_s[0]
            if reply[0] == "ok":
                return reply[1]
            from payload.model.backends import probabilities

            spec, raw = self._out_spec, reply[1]
            return InferenceResult({spec.name: raw}, probabilities(spec, raw), reply[2])
        self._kill()
        self._failed(f"inference failed: {reply[1]}")
        return None

    def close(self) -> None:
        """Stop the worker (politely, then by force); safe from any thread, idempotent."""
        self._closed.set()
        proc, conn = self._proc, self._conn
        if conn is not None:
            with contextlib.suppress(OSError, EOFError, BrokenPipeError):
                conn.send(None)
        if proc is not None:
            proc.join(0.3)
        self._kill()
