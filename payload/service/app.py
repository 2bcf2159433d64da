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
from dataclasses import dataclass
from typing import Any

from payload.config import Config
from payload.mavlink import messages as mm
from payload.mavlink.announce import Announcer
from payload.mavlink.connection import parse_connection
from payload.mavlink.link import MavLink, is_autopilot_heartbeat
from payload.mavlink.telemetry import RebootDetector, Telemetry
from payload.mavlink.timesync import TimesyncEstimator
from payload.model.metadata import ModelMetadata
from payload.service import health as hl
from payload.service import sdnotify
from payload.service.capture import CaptureThread, Frame, Source
from payload.service.inference import InferenceSupervisor
from payload.service.targeting import Target, intrinsics_for, solve_target

log = logging.getLogger("payload.service")

HEARTBEAT_TIMEOUT_S = 3.0
INTERVAL_RETRY_S = 1.0
INTERVAL_TRIES = 5
TIMESYNC_PERIOD_S = 1.0
BOOT_MS_MESSAGES = ("ATTITUDE", "GLOBAL_POSITION_INT", "SYSTEM_TIME", "LOCAL_POSITION_NED")
VEHICLE_STATE_MESSAGES = ("ATTITUDE", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED")  # autopilot only


@dataclass(frozen=True)
class Outgoing:
    """A target ready to send, with the capture time of its frame."""

    frame_index: int
    t_ns: int
    target: Target


def _put_latest(q: asyncio.Queue, item: Any) -> bool:
    """Put into a queue of one, replacing what is there; True if something was dropped."""
    dropped = False
    if q.full():
        q.get_nowait()
        dropped = True
    q.put_nowait(item)
    return dropped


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
        self.telemetry = Telemetry()
        self.reboot = RebootDetector(HEARTBEAT_TIMEOUT_S)
        self.timesync = TimesyncEstimator()
        self.spec = parse_connection(cfg.mavlink.connection) if cfg.mavlink.connection else None
        self.link: MavLink | None = None
        self.capture: CaptureThread | None = None
        self.supervisor: InferenceSupervisor | None = None
        self.perception: Any = None
        self._perception_gen = -1
        self._intrinsics: dict[tuple[int, int], Any] = {}
        self._interval_acks: set[int] = set()
        self._interval_due: dict[int, int] = {}  # message id -> tries left
        self._interval_next = 0.0
        self.interval_requests = 0  # how many SET_MESSAGE_INTERVAL commands were sent (for tests/status)
        self.stale_dropped = 0
        self._errors: dict[str, int] = {}
        self.no_target_reason = ""
        self._stop = asyncio.Event()
        self._loop: asyncio.AbstractEventLoop | None = None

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
        if _put_latest(self._frames, frame):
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
                self.announcer.update("backend", f"fallback-{self.health.backend}", mm.SEVERITY["error"],
                                      f"backend fallback to {self.health.backend}")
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
                    self.perception = self.perception_factory(self.meta, self.cfg.perception, sup.input)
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
            _put_latest(self._results, (frame, result, perception))

    def _frame_error(self, stage: str, exc: Exception) -> None:
        """Count a per-frame failure; log the first of a kind and then every 100th."""
        self.health.inference_failures += stage == "inference"
        key = f"{stage}:{type(exc).__name__}"
        n = self._errors.get(key, 0) + 1
        self._errors[key] = n
        if n == 1 or n % 100 == 0:
            log.error("%s: frame skipped (%d so far): %s: %s", stage, n, type(exc).__name__, exc)

    # decision ---------------------------------------------------------------------------------
    def _intrinsics_for(self, shape: tuple[int, ...]) -> Any:
        key = (int(shape[1]), int(shape[0]))
        intr = self._intrinsics.get(key)
        if intr is None:
            from payload import geometry

            cam = self.cfg.camera
            base = intrinsics_for(cam, cam.width or key[0], cam.height or key[1])
            intr = base if (base.width, base.height) == key else geometry.scale_intrinsics(base, *key)
            self._intrinsics[key] = intr
        return intr

    def _decide(self, frame: Frame, result: Any, perception: Any) -> Outgoing | None:
        now = self.clock_ns()
        intr = self._intrinsics_for(frame.image.shape)
        min_clear = None
        m = self.cfg.perception.min_clearance_m
        height = self.telemetry.height_m(now, 1_000_000_000)
        if m > 0 and height is not None:
            from payload.perception.landing import clearance_px_from_metres

            min_clear = clearance_px_from_metres(m, height, intr.fx)
        decision = perception.decide(result, frame.t_ns / 1e9, frame.image.shape, min_clear)
        self.health.verdict = "safe" if decision.square_safe else "unsafe"
        reason = ""
        target = None
        history = getattr(getattr(perception, "evaluator", None), "history", None)
        if decision.landing_px is None:
            reason = "no pixel is safe enough"
        elif self.cfg.perception.e2 and history is not None and len(history) < history.n:
            reason = "E2 history not yet full"  # too few frames to trust that a hazard is not flickering
        elif m > 0 and height is None:
            reason = "min_clearance_m set but no height known"
        else:
            target, reason = solve_target(decision.landing_px, intr, self.cfg.camera, self.cfg.mavlink,
                                          self.telemetry, frame.t_ns, now)
        if target is None:
            if reason != self.no_target_reason:
                log.info("decision: no target: %s", reason)
            self.no_target_reason = reason
            if decision.landing_px is None:
                self.announcer.update("site", "none", mm.SEVERITY["warning"], "no safe landing site")
            elif reason.startswith("E2 history"):
                pass  # a second of warm-up is not a degraded state worth a WARNING
            else:
                self.announcer.update("site", f"blocked:{reason}", mm.SEVERITY["warning"],
                                      f"no target: {reason}")
            return None
        self.no_target_reason = ""
        self.announcer.update("site", "ok", mm.SEVERITY["info"], "landing site found")
        return Outgoing(frame.index, frame.t_ns, target)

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
                _put_latest(self._targets, out)

    # MAVLink ----------------------------------------------------------------------------------
    def link_up(self, now_s: float | None = None) -> bool:
        age = self.reboot.heartbeat_age(time.monotonic() if now_s is None else now_s)
        return self.link is not None and self.link.state == "open" and age is not None \
            and age <= HEARTBEAT_TIMEOUT_S

    def _link_state(self) -> str:
        if self.link is None:
            return "none"
        if self.link.state != "open":
            return self.link.state
        age = self.reboot.heartbeat_age(time.monotonic())
        if age is None:
            return "waiting"
        return "up" if age <= HEARTBEAT_TIMEOUT_S else "lost"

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
            if not self.link_up():
                continue
            try:
                msg = self._build_target(out)
            except ValueError as exc:  # a target the builders refuse (zero, non-finite): never sent
                self._frame_error("tx", exc)
                continue
            if self.link.send(msg):
                self.health.on_sent((self.clock_ns() - out.t_ns) / 1e6)

    def _on_link_state(self, state: str, detail: str) -> None:
        (log.warning if state == "down" else log.info)("mavlink: %s", detail)

    def _rx_put(self, msg: Any) -> None:
        _put_drop_oldest(self._rx, msg)

    def _request_intervals(self, why: str) -> None:
        log.info("mavlink: requesting telemetry rates (%s)", why)
        ids = list(mm.TELEMETRY_MESSAGES)
        if self.cfg.mavlink.px4_mode == "local_ned":
            ids.append(mm.LOCAL_POSITION_NED_ID)
        self._interval_acks.clear()
        self._interval_due = dict.fromkeys(ids, INTERVAL_TRIES)
        self._interval_next = 0.0

    def _on_reboot(self, why: str) -> None:
        log.warning("mavlink: autopilot %s", why)
        self.timesync.reset()
        self.telemetry.clear()
        self._request_intervals(why)

    def _handle(self, msg: Any) -> None:
        link = self.link
        now_ns = self.clock_ns()
        kind = msg.get_type()
        if kind == "TIMESYNC":
            if msg.tc1 == 0:
                link.send(mm.timesync_reply(now_ns, msg.ts1))
            elif (msg.get_srcSystem(), msg.get_srcComponent()) == (link.system_id, link.target_component):
                # TIMESYNC has no target: a GCS or another companion may answer our request too
                self.timesync.on_reply(msg.tc1, msg.ts1, now_ns)
            return
        if msg.get_srcSystem() != link.system_id:
            return
        if is_autopilot_heartbeat(msg):
            first = self.reboot.heartbeat_age(time.monotonic()) is None
            if self.reboot.on_heartbeat(time.monotonic()):
                self._on_reboot("heartbeat returned after a gap")
            elif first:
                self._request_intervals("autopilot found")
            return
        if kind in BOOT_MS_MESSAGES and msg.get_srcComponent() == link.target_component \
                and self.reboot.on_time_boot_ms(int(msg.time_boot_ms)):
            self._on_reboot("rebooted (time_boot_ms went backwards)")
        if kind == "COMMAND_ACK" and msg.command == mm.mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            if msg.result == mm.mav.MAV_RESULT_ACCEPTED:
                # an ack does not say which message it was for; the oldest outstanding request is acked
                pending = sorted(set(self._interval_due) - self._interval_acks)
                if pending:
                    self._interval_acks.add(pending[0])
                    self._interval_due.pop(pending[0], None)
            return
        if kind in VEHICLE_STATE_MESSAGES and msg.get_srcComponent() != link.target_component:
            return  # e.g. a MAVLink gimbal's own ATTITUDE: not the vehicle's attitude
        self.telemetry.update(msg, now_ns)

    async def _rx_task(self) -> None:
        while True:
            msg = await self._rx.get()
            self._handle(msg)

    def _send_due_intervals(self, now: float) -> None:
        if not self._interval_due or now < self._interval_next or not self.link_up(now):
            return
        link = self.link
        interval_us = 1e6 / self.cfg.mavlink.telemetry_hz
        for mid, left in list(self._interval_due.items()):
            link.send(mm.set_message_interval(link.system_id, link.target_component, mid, interval_us))
            self.interval_requests += 1
            if left <= 1:
                self._interval_due.pop(mid)  # not supported by this autopilot, most likely
            else:
                self._interval_due[mid] = left - 1
        self._interval_next = now + INTERVAL_RETRY_S

    async def _link_task(self) -> None:
        period = 1.0 / self.cfg.mavlink.heartbeat_hz
        next_hb = next_ts = 0.0
        while True:
            now = time.monotonic()
            link = self.link
            if now >= next_hb:
                link.send(mm.heartbeat(self._system_state()))
                next_hb = now + period
            if link.latched and now >= next_ts and self.link_up(now):
                ts = self.clock_ns()
                self.timesync.sent(ts)
                link.send(mm.timesync_request(ts))
                next_ts = now + TIMESYNC_PERIOD_S
            self._send_due_intervals(now)
            if self.link_up(now):
                for severity, text in self.announcer.due(now):
                    link.send(mm.statustext(severity, text))
            self.health.link = self._link_state()
            await asyncio.sleep(min(0.2, period))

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
        return "active"

    async def _health_task(self, pool: ThreadPoolExecutor) -> None:
        loop = asyncio.get_running_loop()
        period = self.cfg.service.status_period_s
        while True:
            await asyncio.sleep(period)
            self.health.state = self._system_state()
            self.health.link = self._link_state()
            pi = await loop.run_in_executor(pool, hl.pi_status)
            snap = self.health.snapshot(pi=pi)
            snap["stale_dropped"] = self.stale_dropped
            snap["restarts"] = self.supervisor.restarts if self.supervisor else 0
            rtt = self.timesync.rtt_ns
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
        self._rx: asyncio.Queue = asyncio.Queue(maxsize=1000)
        if install_signals:
            for sig in (signal.SIGTERM, signal.SIGINT):
                loop.add_signal_handler(sig, self.stop)
        infer_pool = ThreadPoolExecutor(1, thread_name_prefix="infer")
        misc_pool = ThreadPoolExecutor(1, thread_name_prefix="health")
        cfg = self.cfg
        self.supervisor = InferenceSupervisor(
            self.recipes, watchdog_s=cfg.model.watchdog_s, max_restarts=cfg.model.max_restarts,
            on_event=lambda k, d: self._threadsafe(self._on_inference_event, k, d),
        )
        tasks = [
            asyncio.create_task(self._inference_task(infer_pool), name="inference"),
            asyncio.create_task(self._decision_task(), name="decision"),
            asyncio.create_task(self._health_task(misc_pool), name="health"),
        ]
        if self.spec is not None:
            self.link = MavLink(
                self.spec, lambda m: self._threadsafe(self._rx_put, m),
                source_component=cfg.mavlink.source_component, system_id=cfg.mavlink.target_system,
                on_state=lambda s, d: self._threadsafe(self._on_link_state, s, d),
            )
            self.link.start()
            tasks += [
                asyncio.create_task(self._rx_task(), name="mavlink-rx"),
                asyncio.create_task(self._tx_task(), name="mavlink-tx"),
                asyncio.create_task(self._link_task(), name="mavlink-link"),
            ]
        else:
            log.warning("mavlink: no connection configured (mavlink.connection): targets are not sent")
        self.capture = CaptureThread(
            cfg.camera.source,
            lambda f: self._threadsafe(self._on_frame, f),
            lambda s, d: self._threadsafe(self._on_camera, s, d),
            opener=self.source_opener, loop=cfg.camera.loop,
        )
        if self.source_opener is None:
            from payload.service.capture import open_source

            c = cfg.camera
            self.capture.opener = lambda: open_source(c.source, loop=c.loop, width=c.width, height=c.height,
                                                      fps=c.fps)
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
        if self.link is not None and self.link.state == "open":
            self.link.send(mm.heartbeat("stopping"))
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        if self.capture is not None:
            self.capture.stop(0.5)
        if self.supervisor is not None:
            self.supervisor.close()
        if self.link is not None:
            self.link.stop(0.5)
        for p in pools:
            p.shutdown(wait=False, cancel_futures=True)
        log.info("service: stopped in %.2f s", time.monotonic() - t0)


def _put_drop_oldest(q: asyncio.Queue, item: Any) -> None:
    if q.full():
        q.get_nowait()
    q.put_nowait(item)
