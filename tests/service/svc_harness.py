"""Service test harness: a config for the loopback tests and a Service running on its own thread."""

from __future__ import annotations

import asyncio
import contextlib
import threading
import time
from collections.abc import Iterator
from typing import Any

from payload.config import Config, load_config
from payload.service.app import Service
from tests.fakes.service import META, FakeRecipe

BASE = {
    "camera.hfov_deg": "60",
    "perception.e1_kernel": "5",
    "perception.min_clearance_px": "8",
    "service.status_period_s": "1",
    "service.statustext_min_interval_s": "0.5",
    "model.watchdog_s": "1",
}


def make_config(port: int, **overrides: Any) -> Config:
    link = {"mavlink.connection": f"udpout:127.0.0.1:{port}", "camera.source": "/dev/video-test"}
    items = dict(BASE, **link)
    items.update({k.replace("__", "."): str(v) for k, v in overrides.items()})
    return load_config(None, list(items.items()))


@contextlib.contextmanager
def running(
    cfg: Config, *, recipes: list | None = None, source: Any = None, meta: Any = META, **extra: Any
) -> Iterator[Service]:
    """Run a Service on its own thread and event loop; stop it (and check it stopped) on exit."""
    kw: dict[str, Any] = dict(extra)
    if source is not None:
        kw["source_opener"] = lambda: source
    svc = Service(cfg, recipes=recipes or [FakeRecipe()], meta=meta, **kw)
    result: list[int] = []
    th = threading.Thread(
        target=lambda: result.append(asyncio.run(svc.run(install_signals=False))), daemon=True, name="service"
    )
    th.start()
    deadline = time.monotonic() + 5
    while svc._loop is None and time.monotonic() < deadline:
        time.sleep(0.01)
    try:
        yield svc
    finally:
        svc._loop.call_soon_threadsafe(svc.stop)
        th.join(5)
        assert not th.is_alive(), "service did not stop"
        assert result == [0]
