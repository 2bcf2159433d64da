"""Run a backend over a video with decode, inference and post-processing overlapped.

Three stages in three threads, joined by small bounded queues:
  reader:  decode a frame and preprocess it (OpenCV releases the GIL)
  caller:  `backend.infer` (LiteRT/libedgetpu release the GIL during invoke)
  post:    the caller's `on_result` in frame order (decide, annotate, write, report)
so the throughput is set by the slowest stage, normally the invoke.

Deterministic mode processes every frame. Realtime mode paces the reader at the video's fps (as a
camera delivers frames) and hands frames over through a one-slot mailbox: the newest frame wins,
an older frame not yet taken by inference is dropped and counted, as the live service does.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np

from payload.model.backend import Backend, InferenceResult
from payload.perception.video import VideoReader

_END = object()


@dataclass
class FrameItem:
    """One decoded frame on its way through the stages."""

    index: int  # frame index in the video
    timestamp: float
    frame: np.ndarray
    model_input: np.ndarray
    timings_ms: dict[str, float] = field(default_factory=dict)


@dataclass
class RunStats:
    """Counts and wall time of one run."""

    frames_read: int = 0
    frames_processed: int = 0
    frames_dropped: int = 0
    wall_s: float = 0.0

    @property
    def fps(self) -> float:
        return self.frames_processed / self.wall_s if self.wall_s > 0 else 0.0


class LatestSlot:
    """A one-item mailbox: `put` replaces an item not yet taken (and reports it), `get` waits."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._item: object = None
        self._has = False

    def put(self, item: object) -> bool:
        """Store `item`; True when it replaced one that nobody took (a dropped frame)."""
        with self._cond:
            dropped = self._has
            self._item, self._has = item, True
            self._cond.notify()
            return dropped

    @property
    def pending(self) -> bool:
        """An item is waiting to be taken."""
        return self._has

    def get(self, timeout: float | None = None) -> object:
        with self._cond:
            if not self._cond.wait_for(lambda: self._has, timeout):
                raise queue.Empty
            item, self._item, self._has = self._item, None, False
            return item


def run_video(
    reader: VideoReader,
    backend: Backend,
    preprocess: Callable[[np.ndarray], np.ndarray],
    on_result: Callable[[FrameItem, InferenceResult], None],
    *,
    realtime: bool = False,
    max_frames: int | None = None,
    depth: int = 3,
) -> RunStats:
    """Run every frame (or, realtime, the newest frame whenever inference is free) through the stages.

    Exceptions from any stage stop the run and are re-raised here.
    """
    stats = RunStats()
    stop = threading.Event()
    errors: list[BaseException] = []
    to_infer: queue.Queue | LatestSlot = LatestSlot() if realtime else queue.Queue(maxsize=depth)
    to_post: queue.Queue = queue.Queue(maxsize=depth)

    def put(q: queue.Queue, item: object) -> bool:
        while not stop.is_set():
            try:
                q.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def read() -> None:
        frames = reader.frames()
        try:
            start = time.perf_counter()
            while not stop.is_set():
                t0 = time.perf_counter()
                got = next(frames, None)
                if got is None:
                    break
                index, ts, frame = got
                if max_frames is not None and index >= max_frames:
                    break
                t1 = time.perf_counter()
                x = preprocess(frame)
                t2 = time.perf_counter()
                timings = {"decode": (t1 - t0) * 1e3, "preprocess": (t2 - t1) * 1e3}
                item = FrameItem(index, ts, frame, x, timings)
                stats.frames_read += 1
                if isinstance(to_infer, LatestSlot):
                    delay = start + ts - time.perf_counter()
                    if delay > 0:  # a camera delivers frame `index` at its timestamp, not earlier
                        time.sleep(delay)
                    stats.frames_dropped += to_infer.put(item)
                elif not put(to_infer, item):
                    break
        except BaseException as exc:  # handed to the caller's thread
            errors.append(exc)
            stop.set()
        finally:
            if isinstance(to_infer, LatestSlot):
                while not stop.is_set() and to_infer.pending:  # the end marker must not drop the last frame
                    time.sleep(0.002)
                to_infer.put(_END)
            else:
                put(to_infer, _END)

    def post() -> None:
        try:
            while True:
                got = to_post.get()
                if got is _END:
                    return
                item, result = got
                on_result(item, result)
                stats.frames_processed += 1
        except BaseException as exc:
            errors.append(exc)
            stop.set()
            while to_post.get() is not _END:  # drain so the inference loop never blocks
                pass

    # The stages already run in parallel; OpenCV's own worker pool would compete with the invoke for
    # the cores (measured on 2 cores: replay/bare-invoke ratio 0.946 with the pool, 0.958 without).
    cv_threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    t_start = time.perf_counter()
    reader_thread = threading.Thread(target=read, name="payload-decode", daemon=True)
    post_thread = threading.Thread(target=post, name="payload-post", daemon=True)
    reader_thread.start()
    post_thread.start()
    try:
        while not stop.is_set():
            try:
                got = to_infer.get(timeout=0.1)
            except queue.Empty:
                continue
            if got is _END:
                break
            result = backend.infer(got.model_input)
            got.timings_ms["infer"] = result.invoke_ms
            if not put(to_post, (got, result)):
                break
    except BaseException as exc:
        errors.append(exc)
        stop.set()
    finally:
        to_post.put(_END)
        post_thread.join()
        stop.set()
        reader_thread.join(timeout=5.0)
        cv2.setNumThreads(cv_threads)
    stats.wall_s = time.perf_counter() - t_start
    if errors:
        raise errors[0]
    return stats
