"""A local frame stream with capture timestamps: `camera.source = "stream:HOST:PORT"` (TCP) or
`"stream:/path/to.sock"` (UNIX socket). Made for simulators and other local producers.

The producer listens; the service connects (and reconnects with the capture back-off). Each frame is
a 24-byte little-endian header followed by the pixels:

    magic  4s  b"PLF1"
    t_ns   u64 exposure time on CLOCK_MONOTONIC of this machine, ns (Python: time.monotonic_ns())
    seq    u32 frame counter of the producer
    width  u16, height u16
    chans  u8  1 (gray) or 3 (BGR), then 3 zero bytes
    pixels width*height*chans bytes, row-major uint8

The exposure time becomes the frame's capture time (so LANDING_TARGET.time_usec and the
telemetry lookup use it), clamped to the receive time: a stamp from the future is not trusted.
A bad magic, an impossible size or no frame for `timeout_s` closes the source (camera lost).
"""

from __future__ import annotations

import socket
import struct
import time

import numpy as np

MAGIC = b"PLF1"
HEADER = struct.Struct("<4sQIHHB3x")
MAX_SIDE = 8192


def parse_stream_address(spec: str) -> tuple[str, int] | str:
    """("host", port) for `stream:HOST:PORT`, the path for `stream:/path`; ValueError otherwise."""
    rest = spec.strip()[len("stream:") :]
    if rest.startswith("/"):
        return rest
    host, sep, port = rest.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"camera source {spec!r}: expected stream:HOST:PORT or stream:/path/to.sock")
    return host, int(port)


def encode_frame(image: np.ndarray, t_ns: int, seq: int = 0) -> bytes:
    """Header + pixels of one uint8 gray (H, W) or BGR (H, W, 3) frame."""
    img = np.ascontiguousarray(image, dtype=np.uint8)
    chans = 1 if img.ndim == 2 else int(img.shape[2])
    if chans not in (1, 3) or not 0 < img.shape[0] <= MAX_SIDE or not 0 < img.shape[1] <= MAX_SIDE:
        raise ValueError(f"frame shape {img.shape}: expected (H, W) or (H, W, 3), sides 1..{MAX_SIDE}")
    return HEADER.pack(MAGIC, int(t_ns), seq & 0xFFFFFFFF, img.shape[1], img.shape[0], chans) + img.tobytes()


class StreamSource:
    """Client side: connects to the producer and reads framed images; `stamp_ns` is the last exposure."""

    def __init__(self, spec: str, *, timeout_s: float = 2.0) -> None:
        self.name = spec
        addr = parse_stream_address(spec)
        family = socket.AF_UNIX if isinstance(addr, str) else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_STREAM)
        sock.settimeout(timeout_s)
        try:
            sock.connect(addr)
        except OSError as exc:
            sock.close()
            raise OSError(f"camera stream {spec} cannot be opened ({exc})") from None
        self._sock = sock
        self.stamp_ns: int | None = None
        self.seq = -1

    def _read_exact(self, n: int) -> bytes | None:
        buf = bytearray(n)
        view = memoryview(buf)
        got = 0
        while got < n:
            k = self._sock.recv_into(view[got:], n - got)
            if k == 0:
                return None
            got += k
        return bytes(buf)

    def read(self) -> np.ndarray | None:
        """The next frame, or None when the producer closed, stalled or sent garbage."""
        try:
            head = self._read_exact(HEADER.size)
            if head is None:
                return None
            magic, t_ns, seq, w, h, chans = HEADER.unpack(head)
            if magic != MAGIC or chans not in (1, 3) or not (0 < w <= MAX_SIDE and 0 < h <= MAX_SIDE):
                return None
            data = self._read_exact(w * h * chans)
        except OSError:
            return None
        if data is None:
            return None
        self.stamp_ns = min(int(t_ns), time.monotonic_ns())
        self.seq = seq
        shape = (h, w) if chans == 1 else (h, w, chans)
        return np.frombuffer(data, dtype=np.uint8).reshape(shape)

    def close(self) -> None:
        self._sock.close()
