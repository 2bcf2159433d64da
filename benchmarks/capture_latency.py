"""Measure a camera source's capture latency, for `camera.latency_ms`: point it at a flashing screen.

    python -m benchmarks.capture_latency --source rtsp://... [--flips 20] [--period 0.6]

A full-screen window on this machine flips between black and white every `--period` seconds; the
camera, pointed at the screen, is read exactly as the service reads it (`open_source`, stamped on
the monotonic clock when `read()` returns). For each flip, the first frame whose centre brightness
has crossed half-way to the new level gives `observed = t_read - t_flip`. The camera exposes at a
random moment after the flip (uniform over one frame period), so

    latency ~= median(observed) - frame_period / 2

which still includes the screen's own lag (one refresh plus the panel's input lag: a few ms to
tens of ms), so the figure is an upper bound; set `camera.latency_ms` to it (or a bit less).
Needs a display (cv2.imshow); not a test. `flip_latencies` is the pure part (tested).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import threading
import time

import numpy as np


def flip_latencies(
    flips: list[tuple[int, bool]], frames: list[tuple[int, float]], dark: float, bright: float
) -> list[float]:
    """Observed flip -> frame delays in ms: for each flip (t_ns, to_white), the first frame read
    after it whose brightness crossed the midpoint of `dark` and `bright` towards the new level.
    Flips with no such frame before the next flip are skipped."""
    mid = (dark + bright) / 2
    out: list[float] = []
    times = [f[0] for f in frames]
    for i, (t_flip, white) in enumerate(flips):
        t_next = flips[i + 1][0] if i + 1 < len(flips) else None
        j = int(np.searchsorted(times, t_flip, side="right"))
        while j < len(frames) and (t_next is None or frames[j][0] < t_next):
            level = frames[j][1]
            if (level > mid) == white:
                out.append((frames[j][0] - t_flip) / 1e6)
                break
            j += 1
    return out


def estimate_ms(observed_ms: list[float], frame_period_s: float) -> float:
    """Capture latency estimate: the median observed delay less half a frame period (>= 0)."""
    return max(0.0, statistics.median(observed_ms) - frame_period_s * 1e3 / 2)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--source", required=True, help="camera.source, as for payload run")
    ap.add_argument("--flips", type=int, default=20)
    ap.add_argument("--period", type=float, default=0.6, help="seconds between flips")
    ap.add_argument("--width", type=int, default=0)
    ap.add_argument("--height", type=int, default=0)
    args = ap.parse_args(argv)
    import cv2

    from payload.service.capture import open_source

    try:
        src = open_source(args.source, width=args.width, height=args.height)
    except OSError as exc:
        print(f"capture_latency: error: {exc}", file=sys.stderr)
        return 2
    frames: list[tuple[int, float]] = []
    stop = threading.Event()

    def reader() -> None:
        while not stop.is_set():
            img = src.read()
            t = time.monotonic_ns()
            if img is None:
                break
            h, w = img.shape[:2]
            frames.append((t, float(img[h // 3 : 2 * h // 3, w // 3 : 2 * w // 3].mean())))

    th = threading.Thread(target=reader, daemon=True)
    th.start()
    cv2.namedWindow("flash", cv2.WND_PROP_FULLSCREEN)
    cv2.setWindowProperty("flash", cv2.WND_PROP_FULLSCREEN, cv2.WINDOW_FULLSCREEN)
    screens = {False: np.zeros((720, 1280), np.uint8), True: np.full((720, 1280), 255, np.uint8)}
    flips: list[tuple[int, bool]] = []
    try:
        for i in range(args.flips + 2):
            white = bool(i % 2)
            cv2.imshow("flash", screens[white])
            cv2.waitKey(1)
            flips.append((time.monotonic_ns(), white))
            time.sleep(args.period)
    finally:
        stop.set()
        th.join(2)
        src.close()
        cv2.destroyAllWindows()
    if len(frames) < 10:
        print("capture_latency: error: too few frames read", file=sys.stderr)
        return 2
    levels = np.array([f[1] for f in frames])
    dark, bright = float(np.percentile(levels, 5)), float(np.percentile(levels, 95))
    if bright - dark < 20:
        print("capture_latency: error: the camera does not see the screen flash", file=sys.stderr)
        return 2
    obs = flip_latencies(flips[2:], frames, dark, bright)  # the first two flips: the window settling
    if not obs:
        print("capture_latency: error: no flip was seen in the frames", file=sys.stderr)
        return 2
    period = float(np.median(np.diff([f[0] for f in frames]))) / 1e9
    print(f"frames {len(frames)} ({1 / period:.1f} fps), flips seen {len(obs)} of {len(flips) - 2}")
    med = statistics.median(obs)
    print(f"observed flip -> read: median {med:.1f} ms, min {min(obs):.1f}, max {max(obs):.1f}")
    print(f"camera.latency_ms ~ {estimate_ms(obs, period):.0f} (includes the screen's lag: an upper bound)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
