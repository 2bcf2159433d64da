"""Reading a video file frame by frame, with clear errors for missing, unreadable or empty files."""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from payload.errors import InputError


@dataclass(frozen=True)
class VideoInfo:
    """What the container says: fps (0 when unknown), frame count (0 when unknown), frame size."""

    path: Path
    fps: float
    frame_count: int
    width: int
    height: int


class VideoReader:
    """A cv2.VideoCapture on a file that raises InputError instead of failing silently."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise InputError(f"video {self.path}: no such file")
        if not self.path.is_file():
            raise InputError(f"video {self.path}: not a file")
        # FFmpeg's own log ("moov atom not found") would add lines to our one-line error; read once.
        os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
        self._cap = cv2.VideoCapture(str(self.path))
        if not self._cap.isOpened():
            raise InputError(
                f"video {self.path}: cannot be opened as a video (unknown format, corrupt or truncated)"
            )
        fps = float(self._cap.get(cv2.CAP_PROP_FPS) or 0.0)
        if not np.isfinite(fps) or fps <= 0 or fps > 1000:
            fps = 0.0
        count = int(max(0, self._cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0))
        ok, first = self._cap.read()
        if not ok or first is None:
            self._cap.release()
            raise InputError(f"video {self.path}: contains no readable frames")
        self._first: np.ndarray | None = first
        self.info = VideoInfo(self.path, fps, count, int(first.shape[1]), int(first.shape[0]))
        self._index = 0

    def timestamp(self, index: int) -> float:
        """Seconds from the start of frame `index` (index / fps; 0.1 s steps when fps is unknown)."""
        return index / (self.info.fps or 10.0)

    def frames(self) -> Iterator[tuple[int, float, np.ndarray]]:
        """(index, timestamp_s, BGR frame) until the end of the file."""
        while True:
            if self._first is not None:
                frame, self._first = self._first, None
            else:
                ok, frame = self._cap.read()
                if not ok or frame is None:
                    return
            i = self._index
            self._index += 1
            yield i, self.timestamp(i), frame

    def close(self) -> None:
        self._cap.release()

    def __enter__(self) -> VideoReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
