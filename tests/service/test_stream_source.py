"""The local frame stream (`camera.source = stream:HOST:PORT`): framing, exposure stamps, failures."""

from __future__ import annotations

import socket
import threading
import time

import numpy as np
import pytest

from payload.service.capture import CaptureThread, describe_source, open_source
from payload.service.stream import HEADER, encode_frame, parse_stream_address


def _serve(payloads: list[bytes], *, unix_path: str | None = None, hold_s: float = 0.0):
    """A one-connection producer on 127.0.0.1 (or a UNIX socket) sending `payloads`: (spec, thread)."""
    if unix_path:
        srv = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        srv.bind(unix_path)
        spec = f"stream:{unix_path}"
    else:
        srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        srv.bind(("127.0.0.1", 0))
        spec = f"stream:127.0.0.1:{srv.getsockname()[1]}"
    srv.listen(1)
    srv.settimeout(5.0)

    def run():
        try:
            conn, _ = srv.accept()
        except OSError:
            return
        with conn:
            for p in payloads:
                conn.sendall(p)
            time.sleep(hold_s)
        srv.close()

    t = threading.Thread(target=run, daemon=True)
    t.start()
    return spec, t


def _frame(seed: int, shape=(48, 64, 3)) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, shape, dtype=np.uint8)


@pytest.mark.parametrize(
    "text,addr",
    [
        ("stream:127.0.0.1:5600", ("127.0.0.1", 5600)),
        ("stream:/run/cam.sock", "/run/cam.sock"),
    ],
)
def test_stream_addresses(text, addr):
    assert describe_source(text) == "stream"
    assert parse_stream_address(text) == addr


@pytest.mark.parametrize(
    "text",
    [
        "stream:",
        "stream:host",
        "stream:host:0",
        "stream:host:99999",
        "stream::5",
    ],
)
def test_bad_stream_addresses_are_refused(text):
    with pytest.raises(ValueError, match="stream:HOST:PORT"):
        parse_stream_address(text)


def test_frames_round_trip_with_their_exposure_time(tmp_path):
    t0 = time.monotonic_ns() - 50_000_000
    frames = [_frame(1), _frame(2, (48, 64)), _frame(3)]
    spec, t = _serve([encode_frame(f, t0 + i * 1000, seq=7 + i) for i, f in enumerate(frames)])
    src = open_source(spec)
    got = [(src.read(), src.stamp_ns, src.seq) for _ in frames]
    assert src.read() is None  # producer closed
    src.close()
    t.join(2)
    for i, (img, stamp, seq) in enumerate(got):
        assert np.array_equal(img, frames[i]) and stamp == t0 + i * 1000 and seq == 7 + i


def test_unix_socket_stream(tmp_path):
    frame = _frame(4)
    spec, t = _serve([encode_frame(frame, 123)], unix_path=str(tmp_path / "cam.sock"))
    src = open_source(spec)
    assert np.array_equal(src.read(), frame) and src.stamp_ns == 123
    src.close()
    t.join(2)


def test_stamp_from_the_future_is_clamped_to_receive_time():
    spec, t = _serve([encode_frame(_frame(5), time.monotonic_ns() + 10**12)])
    src = open_source(spec)
    before = time.monotonic_ns()
    assert src.read() is not None
    assert before <= src.stamp_ns <= time.monotonic_ns()
    src.close()
    t.join(2)


def test_garbage_and_truncated_frames_end_the_source():
    good = encode_frame(_frame(6), 1)
    bad_magic = b"XXXX" + good[4:]
    spec, t = _serve([bad_magic])
    src = open_source(spec)
    assert src.read() is None
    src.close()
    spec, t2 = _serve([good[: HEADER.size + 10]])
    src = open_source(spec)
    assert src.read() is None
    src.close()
    t.join(2)
    t2.join(2)


def test_stalled_producer_counts_as_lost():
    spec, t = _serve([], hold_s=1.5)
    from payload.service.stream import StreamSource

    src = StreamSource(spec, timeout_s=0.3)
    t0 = time.monotonic()
    assert src.read() is None
    assert time.monotonic() - t0 < 1.4
    src.close()
    t.join(3)


def test_no_producer_names_the_stream():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(OSError, match=f"camera stream stream:127.0.0.1:{port}"):
        open_source(f"stream:127.0.0.1:{port}")


def test_capture_thread_uses_the_exposure_time():
    stamps = [time.monotonic_ns() - 30_000_000 + i * 1_000_000 for i in range(3)]
    spec, t = _serve([encode_frame(_frame(i), s) for i, s in enumerate(stamps)])
    got, done = [], threading.Event()

    def on_frame(f):
        got.append(f)
        if len(got) == 3:
            done.set()

    cap = CaptureThread(spec, on_frame, lambda s, d: None, backoff_s=(5.0, 5.0))
    cap.start()
    assert done.wait(5)
    cap.stop()
    t.join(2)
    assert [f.t_ns for f in got] == stamps and [f.index for f in got] == [0, 1, 2]
