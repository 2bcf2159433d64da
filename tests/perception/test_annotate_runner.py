"""Annotation drawing, and the overlapped runner: order, drops, error propagation."""

from __future__ import annotations

import queue
import threading

import numpy as np
import pytest

from payload.config import PerceptionConfig
from payload.errors import InputError
from payload.model.backend import InferenceResult, TensorSpec
from payload.model.metadata import ModelMetadata
from payload.perception.annotate import annotate
from payload.perception.pipeline import Perception
from payload.perception.runner import LatestSlot, run_video
from payload.perception.video import VideoReader

SPEC = TensorSpec("image", (1, 64, 64, 1), np.dtype(np.uint8), 1 / 255, 0)


def decision_for(p_safe: np.ndarray, shape=(120, 160, 3)):
    p = Perception(ModelMetadata(), PerceptionConfig(theta_safe=0.5, min_clearance_px=1.0), SPEC)
    probs = np.stack([1 - p_safe, p_safe], axis=-1).astype(np.float32)
    return p.decide(InferenceResult({}, probs, 0.0), 0.0, shape)


def test_annotation_marks_unsafe_red_square_white_when_safe_and_the_landing_pixel():
    p_safe = np.full((64, 64), 0.9, np.float32)
    p_safe[:, :16] = 0.1  # left quarter of the crop unsafe
    d = decision_for(p_safe)
    frame = np.full((120, 160, 3), 128, np.uint8)
    out = annotate(frame, d, fps=3.4)
    assert out.shape == frame.shape and out is not frame and np.all(frame == 128)  # input untouched
    geo = d.geometry
    left = out[60, geo.x0 + 5]
    assert left[2] > 170 and left[1] < 100  # red tint over the dangerous part
    u_e1, _ = geo.to_source(18, 32)  # mask column 18: safe itself, made unsafe by E1 next to the hazard
    assert d.unsafe_mask[32, 18] and not d.danger_mask[32, 18]
    edge = out[60, round(float(u_e1))]
    assert edge[2] > 170 and edge[1] > 120  # orange: unsafe without being confidently dangerous
    u0, v0, u1, _ = d.square_box
    assert d.square_safe and np.all(out[round(v0) + 1, round((u0 + u1) / 2)] == 255)  # white square edge
    u, v = map(round, d.landing_px)
    assert out[v, u][1] == 255 and out[v, u][2] == 0  # green cross


def test_square_black_when_unsafe_and_gray_input():
    d = decision_for(np.full((64, 64), 0.1, np.float32), shape=(120, 160))
    out = annotate(np.full((120, 160), 128, np.uint8), d)
    u0, v0, u1, _ = d.square_box
    assert out.ndim == 3 and np.all(out[round(v0) + 1, round((u0 + u1) / 2)] == 0)


def test_latest_slot_newest_wins():
    slot = LatestSlot()
    assert slot.put(1) is False
    assert slot.put(2) is True  # 1 was never taken: dropped
    assert slot.get() == 2
    with pytest.raises(queue.Empty):
        slot.get(timeout=0.01)
    t = threading.Timer(0.02, slot.put, args=(3,))
    t.start()
    assert slot.get(timeout=2) == 3


def test_runner_keeps_order_and_propagates_errors(make_video, fake_backend):
    video = make_video("v.avi", n=10)
    backend = fake_backend(64)
    p = Perception(ModelMetadata(), PerceptionConfig(), backend.input)
    seen = []
    with VideoReader(video) as reader:
        stats = run_video(reader, backend, p.preprocess, lambda item, r: seen.append(item.index))
    assert seen == list(range(10)) and stats.frames_processed == 10 and stats.frames_dropped == 0

    def boom(item, result):
        if item.index == 3:
            raise InputError("post-processing failed")

    with VideoReader(video) as reader, pytest.raises(InputError, match="post-processing failed"):
        run_video(reader, backend, p.preprocess, boom)

    class Broken(type(backend)):
        def infer(self, frame):
            raise InputError("invoke failed")

    with VideoReader(video) as reader, pytest.raises(InputError, match="invoke failed"):
        run_video(reader, Broken(64), p.preprocess, lambda item, r: None)

    def bad_pre(frame):
        raise InputError("bad frame")

    with VideoReader(video) as reader, pytest.raises(InputError, match="bad frame"):
        run_video(reader, backend, bad_pre, lambda item, r: None)


def test_video_reader_errors(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        VideoReader(tmp_path / "x.mp4")
    with pytest.raises(InputError, match="not a file"):
        VideoReader(tmp_path)
