"""The asyncio service: one task per concern, queues of one (newest wins), clean stop on SIGTERM/SIGINT.

    capture thread --frame--> [inference task] --result--> [decision task] --target--> [tx task]
    link rx thread --msg--> [rx task]      [link task: heartbeat, TIMESYNC, rates, STATUSTEXT]
    [health task: log line, JSON status]   [watchdog task: systemd WATCHDOG=1]

Blocking work (camera reads, the MAVLink socket, the inference worker pipe) lives on threads or in the
worker process; the event loop only moves small objects and does the per-frame decision.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import signal
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from payload.config import Config
from payload.mavlink import messages as mm
from payload.mavlink.announce import Announcer
from payload.mavlink.connection import parse_connection
from payload.mavlink.session import MavlinkSession, put_drop_oldest
from payload.mavlink.telemetry import Telemetry
from payload.model.metadata import ModelMetadata
from payload.service import health as hl
from payload.service import sdnotify
from payload.service.capture import CaptureThread, Frame, Source
from payload.service.decision import DecisionPolicy, Outgoing
from payload.service.inference import InferenceSupervisor

log = logging.getLogger("payload.service")

__all__ = ["Outgoing", "Service"]


class Service:
    """`payload run`: wire capture, isolated inference, perception, MAVLink and health together."""

    def __init__(
        self,
        cfg: Config,
        *,
        recipes: list[Any],
        meta: ModelMetadata,
        perception_factory: Callable[..., Any] | None = None,
        source_opener: Callable[[], Source] | None = None,
        clock_ns: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        self.cfg = cfg
        self.meta = meta
        self.recipes = recipes
        if perception_factory is None:
            from payload.perception.pipeline import Perception

            perception_factory = Perception
        self.perception_factory = perception_factory
        self.source_opener = source_opener
        self.clock_ns = clock_ns
        self.health = hl.Health()
        self.announcer = Announcer(cfg.service.statustext_min_interval_s)
        heights = (cfg.limits.min_height_m, cfg.limits.max_height_m)
        self.session = MavlinkSession(
            cfg.mavlink,
            self.announcer,
            self._system_state,
            clock_ns=clock_ns,
            telemetry=Telemetry(height_range_m=heights),
        )
        self.policy = DecisionPolicy(cfg, self.session.telemetry, self.announcer)
        self.spec = parse_connection(cfg.mavlink.connection) if cfg.mavlink.connection else None
        self.capture: CaptureThread | None = None
        self.supervisor: InferenceSupervisor | None = None
        self.perception: Any = None
        self._perception_gen = -1
        self.stale_dropped = 0
        self._latency_ns = int(cfg.camera.latency_ms * 1e6)
        self._errors: dict[str, int] = {}
        self._stop = asyncio.Event()
        self._loop: asyncio.AbstractEventLoop | None = None

    @property
    def no_target_reason(self) -> str:
        """Why the last frame gave no target ("" when it gave one)."""
        return self.policy.no_target_reason

    # thread -> loop ---------------------------------------------------------------------------
    def _threadsafe(self, fn: Callable[..., None], *args: Any) -> None:
        loop = self._loop
        if loop is None or loop.is_closed():
            return
        with contextlib.suppress(RuntimeError):  # loop closing
            loop.call_soon_threadsafe(fn, *args)

    def stop(self) -> None:
        """Ask the service to stop (from the loop thread; signal handlers call this)."""
        self._stop.set()

    # capture ----------------------------------------------------------------------------------
    def _on_frame(self, frame: Frame) -> None:
        self.health.on_capture(time.monotonic())
        if self._latency_ns:  # the exposure was this long before read() returned (buffering sources)
            frame = Frame(frame.index, frame.image, frame.t_ns - self._latency_ns)
        if put_drop_oldest(self._frames, frame):
            self.health.dropped += 1

    def _on_camera(self, state: str, detail: str) -> None:
        self.health.camera = state
        if state == "open":
            log.info("capture: %s", detail)
            self.announcer.update("camera", "ok", mm.SEVERITY["info"], "camera ok")
        elif state == "lost":
            log.warning("capture: %s", detail)
            self.announcer.update("camera", "lost", mm.SEVERITY["warning"], "camera lost, retrying")
        else:
            log.warning("capture: %s", detail)
            self.announcer.update("camera", "ended", mm.SEVERITY["warning"], "video ended")

    # inference ---------------------------------------------------------------------------------
    def _on_inference_event(self, kind: str, detail: str) -> None:
        if kind == "ready":
            log.info("inference: %s", detail)
            if self.supervisor is not None:
                self.health.backend = self.supervisor.backend_name
            if self.supervisor is not None and self.supervisor.level > 0:
                self.announcer.update(
                    "backend",
                    f"fallback-{self.health.backend}",
                    mm.SEVERITY["error"],
                    f"backend fallback to {self.health.backend}",
                )
            return
        log.warning("inference: %s", detail)
        if kind == "fallback":
            self.announcer.update("backend", "falling-back", mm.SEVERITY["error"], "backend failed, fallback")
        else:
            self.announcer.update("backend", "restarting", mm.SEVERITY["warning"], "backend restarting")

    def _pre_and_infer(self, perception: Any, image: Any) -> Any:
        sup = self.supervisor
        return sup.infer(perception.preprocess(image))

    async def _inference_task(self, pool: ThreadPoolExecutor) -> None:
        loop = asyncio.get_running_loop()
        sup = self.supervisor
        await loop.run_in_executor(pool, sup.ensure)  # open the backend now, not at the first frame
        while True:
            frame: Frame = await self._frames.get()
            if not await loop.run_in_executor(pool, sup.ensure):
                self.health.inference_failures += 1
                continue
            if self._perception_gen != sup.generation:
                # a restarted worker with the same input keeps the E2 history: forgetting recent unsafe
                # pixels would make the first frames after a crash look safer than they are
                if self.perception is None or getattr(self.perception, "input_spec", None) != sup.input:
                    self.perception = self.perception_factory(
                        self.meta, self.cfg.perception, sup.input, self.cfg.frame_gate
                    )
                self._perception_gen = sup.generation
            perception = self.perception
            try:
                result = await loop.run_in_executor(pool, self._pre_and_infer, perception, frame.image)
            except Exception as exc:  # a frame the pipeline cannot take: skip it, keep running
                self._frame_error("inference", exc)
                continue
            if result is None:
                self.health.inference_failures += 1
                continue
            self.health.on_processed(time.monotonic(), result.invoke_ms)
            put_drop_oldest(self._results, (frame, result, perception))

    def _frame_error(self, stage: str, exc: Exception) -> None:
        """Count a per-frame failure; log the first of a kind and then every 100th."""
        self.health.inference_failures += stage == "inference"
        key = f"{stage}:{type(exc).__name__}"
        n = self._errors.get(key, 0) + 1
        self._errors[key] = n
        if n == 1 or n % 100 == 0:
            log.error("%s: frame skipped (%d so far): %s: %s", stage, n, type(exc).__name__, exc)

    # decision ---------------------------------------------------------------------------------
    def _decide(self, frame: Frame, result: Any, perception: Any) -> Outgoing | None:
        try:
            out = self.policy.decide(frame, result, perception, self.clock_ns())
        finally:
            self.health.verdict = "safe" if self.policy.square_safe else "unsafe"
        self.health.on_decided(time.monotonic(), self.policy.gate_reason)
        return out

    async def _decision_task(self) -> None:
        while True:
            frame, result, perception = await self._results.get()
            try:
                out = self._decide(frame, result, perception)
            except Exception as exc:  # uncertain means no target
                self._frame_error("decision", exc)
                out = None
            if out is None:
                while not self._targets.empty():  # a target from an earlier frame must not go out now
                    self._targets.get_nowait()
            else:
                put_drop_oldest(self._targets, out)

    # MAVLink ----------------------------------------------------------------------------------
    def _build_target(self, out: Outgoing) -> Any:
        t = out.target
        # time_usec is always the frame's capture time on our monotonic clock: one clock, monotonic
        # across TIMESYNC resamples and autopilot reboots. ArduPilot jitter-corrects it and uses it for
        # freshness only; PX4 maps it through its own TIMESYNC offset (learned from our replies).
        time_usec = out.t_ns // 1000
        if t.form == "local_ned":
            return mm.landing_target_local_ned(time_usec, t.position, t.distance, t.angle_x, t.angle_y)
        return mm.landing_target_angles(time_usec, t.frame, t.angle_x, t.angle_y, t.distance)

    async def _tx_task(self) -> None:
        max_age_ns = int(self.cfg.mavlink.max_target_age_ms * 1e6)
        while True:
            out: Outgoing = await self._targets.get()
            age = self.clock_ns() - out.t_ns
            if age > max_age_ns:
                self.stale_dropped += 1
                continue
            if not self.session.link_up():
                continue
            try:
                msg = self._build_target(out)
            except ValueError as exc:  # a target the builders refuse (zero, non-finite): never sent
                self._frame_error("tx", exc)
                continue
            if self.session.link.send(msg):
                self.health.on_sent((self.clock_ns() - out.t_ns) / 1e6)

    # health -----------------------------------------------------------------------------------
    def _system_state(self) -> str:
        if self._stop.is_set():
            return "stopping"
        if self.health.camera in ("lost", "ended"):
            return "degraded"
        sup = self.supervisor
        if sup is not None and sup.failures > 0:
            return "degraded"
        if self.health.processed == 0:
            return "standby"
        if self.health.stalled(time.monotonic(), self.cfg.service.stall_s):
            return "degraded"  # frames come in, but none has been judged (errors, or all rejected)
        return "active"

    def _on_link_health(self, state: str) -> None:
        self.health.link = state

    async def _health_task(self, pool: ThreadPoolExecutor) -> None:
        loop = asyncio.get_running_loop()
        period = self.cfg.service.status_period_s
        while True:
            await asyncio.sleep(period)
            self.health.state = self._system_state()
            self.health.link = self.session.link_state()
            pi = await loop.run_in_executor(pool, hl.pi_status)
            snap = self.health.snapshot(pi=pi)
            snap["stale_dropped"] = self.stale_dropped
            snap["restarts"] = self.supervisor.restarts if self.supervisor else 0
            rtt = self.session.timesync.rtt_ns
            snap["timesync_rtt_ms"] = None if rtt is None else round(rtt / 1e6, 3)
            level = logging.WARNING if snap["state"] == "degraded" else logging.INFO
            log.log(level, "status: %s", hl.status_line(snap))
            if self.cfg.service.status_file:
                try:
                    await loop.run_in_executor(pool, hl.write_status_file, self.cfg.service.status_file, snap)
                except OSError as exc:
                    log.warning("status file %s: %s", self.cfg.service.status_file, exc)

    async def _watchdog_task(self, interval: float) -> None:
        while True:
            sdnotify.notify("WATCHDOG=1")
            await asyncio.sleep(interval)

    # lifecycle --------------------------------------------------------------------------------
    async def run(self, install_signals: bool = True) -> int:
        """Run until `stop()` or SIGTERM/SIGINT; returns the exit code (0)."""
        self._loop = loop = asyncio.get_running_loop()
        self._frames: asyncio.Queue = asyncio.Queue(maxsize=1)
        self._results: asyncio.Queue = asyncio.Queue(maxsize=1)
        self._targets: asyncio.Queue = asyncio.Queue(maxsize=1)
        if install_signals:
            for sig in (signal.SIGTERM, signal.SIGINT):
                loop.add_signal_handler(sig, self.stop)
        infer_pool = ThreadPoolExecutor(1, thread_name_prefix="infer")
        misc_pool = ThreadPoolExecutor(1, thread_name_prefix="health")
        cfg = self.cfg
        self.supervisor = InferenceSupervisor(
            self.recipes,
            watchdog_s=cfg.model.watchdog_s,
            max_restarts=cfg.model.max_restarts,
            on_event=lambda k, d: self._threadsafe(self._on_inference_event, k, d),
        )
        tasks = [
            asyncio.create_task(self._inference_task(infer_pool), name="inference"),
            asyncio.create_task(self._decision_task(), name="decision"),
            asyncio.create_task(self._health_task(misc_pool), name="health"),
        ]
        if self.spec is not None:
            self.session.start(self.spec, self._threadsafe)
            tasks += [
                asyncio.create_task(self.session.rx_task(), name="mavlink-rx"),
                asyncio.create_task(self._tx_task(), name="mavlink-tx"),
                asyncio.create_task(self.session.link_task(self._on_link_health), name="mavlink-link"),
            ]
        else:
            log.warning("mavlink: no connection configured (mavlink.connection): targets are not sent")
        self.capture = CaptureThread(
            cfg.camera.source,
            lambda f: self._threadsafe(self._on_frame, f),
            lambda s, d: self._threadsafe(self._on_camera, s, d),
            opener=self.source_opener,
            loop=cfg.camera.loop,
        )
        if self.source_opener is None:
            from payload.service.capture import open_source

            c = cfg.camera
            self.capture.opener = lambda: open_source(
                c.source, loop=c.loop, width=c.width, height=c.height, fps=c.fps
            )
        self.capture.start()
        wd = sdnotify.watchdog_interval_s()
        if wd:
            tasks.append(asyncio.create_task(self._watchdog_task(wd), name="watchdog"))
        sdnotify.notify("READY=1")
        log.info("service: running (source %s, link %s)", cfg.camera.source or "-", self.spec or "-")
        watch = [asyncio.create_task(self._stop.wait(), name="stop"), *tasks]
        done, _ = await asyncio.wait(watch, return_when=asyncio.FIRST_COMPLETED)
        code = 0
        for t in done:
            if t.get_name() != "stop" and t.exception() is not None:
                log.error("service: task %s failed: %s", t.get_name(), t.exception())
                code = 1
        await self._shutdown(watch, infer_pool, misc_pool)
        return code

    async def _shutdown(self, tasks: list[asyncio.Task], *pools: ThreadPoolExecutor) -> None:
        t0 = time.monotonic()
        sdnotify.notify("STOPPING=1")
        self._stop.set()
        self.session.goodbye()
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        if self.capture is not None:
            self.capture.stop(0.5)
        if self.supervisor is not None:
            self.supervisor.close()
        self.session.stop(0.5)
        for p in pools:
            p.shutdown(wait=False, cancel_futures=True)
        log.info("service: stopped in %.2f s", time.monotonic() - t0)
