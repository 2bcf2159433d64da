"""Frame sources (OpenCV V4L2/USB/GStreamer/RTSP/file, picamera2, a local stream) and the capture thread.

Each frame carries its capture time on the monotonic clock (ns): the read time, or the exposure time
a source reports in `stamp_ns` (the local stream, `payload.service.stream`). The thread reopens a lost
source with back-off and reports state changes through a callback; it sleeps (never spins) while the
camera is gone.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

log = logging.getLogger(__name__)

VIDEO_SUFFIXES = {".mp4", ".avi", ".mkv", ".mov", ".m4v", ".webm", ".mpg", ".mpeg", ".h264", ".mjpeg"}


@dataclass(frozen=True)
class Frame:
    index: int
    image: np.ndarray
    t_ns: int  # monotonic capture time


class Source(Protocol):
    name: str

    def read(self) -> np.ndarray | None:
        """The next frame; None when the source has ended or failed (then it is closed and reopened)."""

    def close(self) -> None: ...


def describe_source(text: str) -> str:
    """Which kind of source a string means: index, device, gstreamer, url, picamera2, stream, file."""
    s = text.strip()
    if s.lower().startswith("stream:"):
        return "stream"
    if s.isdigit():
        return "index"
    if s.lower() == "picamera2" or s.lower().startswith("picamera2:"):
        return "picamera2"
    if "!" in s:
        return "gstreamer"
    if "://" in s:
        return "url"
    if s.startswith("/dev/"):
        return "device"
    return "file"


class OpenCVSource:
    """cv2.VideoCapture over an index, a device path, a GStreamer pipeline, an RTSP/HTTP URL or a file.

    A file is paced at its own frame rate (as a camera would be) and optionally loops.
    """

    def __init__(self, spec: str, *, loop: bool = False, width: int = 0, height: int = 0, fps: float = 0.0):
        import cv2

        self.name = spec
        self.kind = describe_source(spec)
        self.loop = loop
        if self.kind == "file" and not Path(spec).exists():
            raise OSError(f"video file {spec} not found")
        if self.kind == "device" and not Path(spec).exists():
            raise OSError(f"camera {spec} not found")
        with contextlib.suppress(AttributeError):  # OpenCV's own warnings would repeat every retry
            cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)
        if self.kind == "index":
            cap = cv2.VideoCapture(int(spec), cv2.CAP_V4L2)
        elif self.kind == "device":
            cap = cv2.VideoCapture(spec, cv2.CAP_V4L2)
        elif self.kind == "gstreamer":
            cap = cv2.VideoCapture(spec, cv2.CAP_GSTREAMER)
        else:
            cap = cv2.VideoCapture(spec)
        if not cap.isOpened():
            cap.release()
            raise OSError(f"camera {spec} cannot be opened")
        if width and height and self.kind in ("index", "device"):
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, width)
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
        if fps and self.kind in ("index", "device"):
            cap.set(cv2.CAP_PROP_FPS, fps)
        self._cap = cap
        self._period = 0.0
        if self.kind == "file":
            file_fps = fps or cap.get(cv2.CAP_PROP_FPS) or 30.0
            self._period = 1.0 / file_fps
        self._next = time.monotonic()

    def read(self) -> np.ndarray | None:
        import cv2

        if self._period:
            delay = self._next - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            self._next = max(self._next + self._period, time.monotonic() - self._period)
        ok, img = self._cap.read()
        if not ok and self.kind == "file" and self.loop:
            self._cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
            ok, img = self._cap.read()
        return img if ok else None

    def close(self) -> None:
        self._cap.release()


class Picamera2Source:
    """The Pi camera through picamera2 (only on a Pi with it installed). Not testable off a Pi."""

    def __init__(self, spec: str, *, width: int = 0, height: int = 0, **_: object):
        try:
            from picamera2 import Picamera2  # type: ignore[import-not-found]
        except ImportError:
            raise OSError("picamera2 is not installed (apt install python3-picamera2)") from None
        self.name = spec
        self._cam = Picamera2()
        size = (width, height) if width and height else (1280, 720)
        self._cam.configure(self._cam.create_video_configuration(main={"size": size, "format": "RGB888"}))
        self._cam.start()

    def read(self) -> np.ndarray | None:
        try:
            return self._cam.capture_array()
        except Exception as exc:
            log.warning("picamera2: %s", exc)
            return None

    def close(self) -> None:
        self._cam.stop()
        self._cam.close()


def open_source(
    spec: str, *, loop: bool = False, width: int = 0, height: int = 0, fps: float = 0.0
) -> Source:
    """Open the right source for `spec`; OSError with a message naming it when it cannot be opened."""
    kind = describe_source(spec)
    if kind == "picamera2":
        return Picamera2Source(spec, width=width, height=height)
    if kind == "stream":
        from payload.service.stream import StreamSource

        try:
            return StreamSource(spec)
        except ValueError as exc:
            raise OSError(str(exc)) from None
    return OpenCVSource(spec, loop=loop, width=width, height=height, fps=fps)


class CaptureThread:
    """Reads frames on a thread, hands each to `on_frame(Frame)`, reopens with back-off on loss.

    `on_state(state, detail)` is called with "open", "lost" (source failed or ended: reopening) and
    "ended" (a non-looping file finished: stop). Both callbacks run on the capture thread.
    """

    def __init__(
        self,
        spec: str,
        on_frame: Callable[[Frame], None],
        on_state: Callable[[str, str], None],
        *,
        opener: Callable[[], Source] | None = None,
        loop: bool = False,
        backoff_s: tuple[float, float] = (0.5, 10.0),
    ) -> None:
        self.spec = spec
        self.on_frame = on_frame
        self.on_state = on_state
        self.opener = opener or (lambda: open_source(spec, loop=loop))
        self.is_file = describe_source(spec) == "file" and not loop
        self.backoff_s = backoff_s
        self.frames = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="capture", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 1.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)

    def _run(self) -> None:
        delay = self.backoff_s[0]
        state = ""
        while not self._stop.is_set():
            try:
                src = self.opener()
            except Exception as exc:
                if state != "lost":
                    self.on_state("lost", f"{exc}; retrying")
                    state = "lost"
                self._stop.wait(delay)
                delay = min(delay * 2, self.backoff_s[1])
                continue
            self.on_state("open", f"camera {src.name} open")
            state = "open"
            got_any = False
            try:
                while not self._stop.is_set():
                    img = src.read()
                    t_ns = getattr(src, "stamp_ns", None) or time.monotonic_ns()
                    if img is None:
                        break
                    got_any = True
                    self.frames += 1
                    self.on_frame(Frame(self.frames - 1, img, t_ns))
            except Exception as exc:
                log.warning("capture: %s", exc)
            finally:
                src.close()
            if self._stop.is_set():
                break
            if self.is_file and got_any:
                self.on_state("ended", f"video {self.spec} ended")
                return
            self.on_state("lost", f"camera {self.spec} lost; reopening")
            state = "lost"
            if got_any:
                delay = self.backoff_s[0]
            self._stop.wait(delay)
            delay = min(delay * 2, self.backoff_s[1])
