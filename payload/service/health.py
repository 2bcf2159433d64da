"""Service health: rates, drops, inference time, capture-to-send latency, Pi throttling, SoC temperature."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

THERMAL_ZONE = Path("/sys/class/thermal/thermal_zone0/temp")


def rate_hz(stamps: deque[float], now: float, window_s: float = 5.0) -> float:
    """Events per second over the last `window_s` seconds (stamps in seconds, oldest first)."""
    while stamps and now - stamps[0] > window_s:
        stamps.popleft()
    if len(stamps) < 2:
        return 0.0
    span = max(now - stamps[0], 1e-9)
    return (len(stamps) - 1) / span if span < window_s else len(stamps) / window_s


def percentile(values: list[float], q: float) -> float | None:
    """Nearest-rank percentile (q in 0..100) or None for no data."""
    if not values:
        return None
    s = sorted(values)
    k = max(0, min(len(s) - 1, round(q / 100.0 * (len(s) - 1))))
    return s[k]


@dataclass
class Health:
    """Counters updated by the tasks; `snapshot()` is the machine-readable status."""

    started: float = field(default_factory=time.monotonic)
    captured: int = 0
    processed: int = 0
    dropped: int = 0
    inference_failures: int = 0
    targets_sent: int = 0
    inference_ms: float | None = None  # exponential moving average
    backend: str = ""
    link: str = "closed"
    camera: str = "closed"
    verdict: str = "unknown"
    state: str = "starting"
    gate_rejected: int = 0  # frames the frame gate rejected
    frame_gate: str = "ok"  # the last frame's gate result: ok or the reason it was rejected
    last_judged: float | None = None  # monotonic time of the last frame decided and passed by the gate
    _capture_t: deque[float] = field(default_factory=deque)
    _process_t: deque[float] = field(default_factory=deque)
    _latency_ms: deque[float] = field(default_factory=lambda: deque(maxlen=500))

    def on_capture(self, now: float) -> None:
        self.captured += 1
        self._capture_t.append(now)

    def on_processed(self, now: float, invoke_ms: float) -> None:
        self.processed += 1
        self._process_t.append(now)
        a = 0.1
        prev = self.inference_ms
        self.inference_ms = invoke_ms if prev is None else (1 - a) * prev + a * invoke_ms

    def on_decided(self, now: float, gate_reason: str) -> None:
        """A frame went through the decision without error (`gate_reason`: why it was rejected)."""
        self.frame_gate = gate_reason or "ok"
        if gate_reason:
            self.gate_rejected += 1
        else:
            self.last_judged = now

    def stalled(self, now: float, stall_s: float) -> bool:
        """Frames are processed but none was judged (decided and passed by the gate) for `stall_s`:
        every frame erroring or rejected is not an ACTIVE payload."""
        last = self.last_judged
        if last is None:
            last = self.started  # since start: frames arrived but never one judged
        return now - last > stall_s

    def on_sent(self, latency_ms: float) -> None:
        self.targets_sent += 1
        self._latency_ms.append(latency_ms)

    def snapshot(self, now: float | None = None, pi: dict[str, Any] | None = None) -> dict[str, Any]:
        now = time.monotonic() if now is None else now
        lat = list(self._latency_ms)
        out: dict[str, Any] = {
            "state": self.state,
            "uptime_s": round(now - self.started, 1),
            "capture_fps": round(rate_hz(self._capture_t, now), 2),
            "processed_fps": round(rate_hz(self._process_t, now), 2),
            "captured": self.captured,
            "processed": self.processed,
            "dropped_frames": self.dropped,
            "inference_failures": self.inference_failures,
            "inference_ms": None if self.inference_ms is None else round(self.inference_ms, 2),
            "latency_ms_p50": _r(percentile(lat, 50)),
            "latency_ms_p99": _r(percentile(lat, 99)),
            "targets_sent": self.targets_sent,
            "backend": self.backend,
            "link": self.link,
            "camera": self.camera,
            "verdict": self.verdict,
            "frame_gate": self.frame_gate,
            "gate_rejected": self.gate_rejected,
        }
        if pi:
            out.update(pi)
        return out


def _r(v: float | None) -> float | None:
    return None if v is None else round(v, 2)


def status_line(s: dict[str, Any]) -> str:
    """The periodic one-line status for the journal."""

    def f(v: Any, unit: str = "") -> str:
        return "-" if v is None else f"{v}{unit}"

    line = (
        f"{s['state']} cam={s['camera']} {f(s['capture_fps'])}fps proc={f(s['processed_fps'])}fps "
        f"drop={s['dropped_frames']} infer={f(s['inference_ms'], 'ms')} lat p50/p99={f(s['latency_ms_p50'])}/"
        f"{f(s['latency_ms_p99'])}ms backend={s['backend'] or '-'} link={s['link']} site={s['verdict']} "
        f"sent={s['targets_sent']}"
    )
    if s.get("frame_gate", "ok") != "ok":
        line += f" gate={s['frame_gate'].replace(' ', '-')}"
    if s.get("soc_temp_c") is not None:
        line += f" soc={s['soc_temp_c']}C"
    if s.get("throttled") is not None:
        line += f" throttled={s['throttled']}"
    return line


def write_status_file(path: str | Path, status: dict[str, Any]) -> None:
    """Atomically replace the JSON status file (readers never see half a file)."""
    p = Path(path)
    tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(status, sort_keys=True) + "\n")
    os.replace(tmp, p)


def read_soc_temp_c(path: Path = THERMAL_ZONE) -> float | None:
    """SoC temperature from sysfs (millidegrees), None where there is no thermal zone."""
    try:
        return round(int(path.read_text().strip()) / 1000.0, 1)
    except (OSError, ValueError):
        return None


def parse_throttled(text: str) -> int | None:
    """`throttled=0x50005` -> 0x50005."""
    _, _, value = text.strip().partition("=")
    try:
        return int(value, 16)
    except ValueError:
        return None


THROTTLE_BITS = {
    0: "under-voltage",
    1: "arm-freq-capped",
    2: "throttled",
    3: "soft-temp-limit",
    16: "under-voltage-occurred",
    17: "freq-capped-occurred",
    18: "throttled-occurred",
    19: "soft-temp-limit-occurred",
}


def throttle_flags(bits: int) -> list[str]:
    return [name for bit, name in THROTTLE_BITS.items() if bits & (1 << bit)]


def read_throttled() -> int | None:
    """`vcgencmd get_throttled` on a Pi; None elsewhere or on any failure."""
    exe = shutil.which("vcgencmd")
    if not exe:
        return None
    try:
        out = subprocess.run([exe, "get_throttled"], capture_output=True, text=True, timeout=1.0, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return parse_throttled(out.stdout) if out.returncode == 0 else None


def pi_status() -> dict[str, Any]:
    """Throttling and SoC temperature where available (blocking: a short subprocess)."""
    out: dict[str, Any] = {}
    temp = read_soc_temp_c()
    if temp is not None:
        out["soc_temp_c"] = temp
    bits = read_throttled()
    if bits is not None:
        out["throttled"] = hex(bits)
        out["throttled_flags"] = throttle_flags(bits)
    return out
