"""Small multi-op graphs: the legacy uint8-internal path and int8 internals with int8 I/O, end to end."""

from __future__ import annotations

import numpy as np
from tflite_builder import OpSpec, TensorSpec, assert_exact, build_model, random_q


def legacy_uint8_model() -> bytes:
    """TF1 fake-quant style: uint8 everywhere, per-tensor weights with zp 128, v1 ops."""
    rng = np.random.default_rng(0)
    tensors = [
        TensorSpec("x", (1, 20, 20, 3), "uint8", 0.02, 128),
        TensorSpec("w", (6, 3, 3, 3), "uint8", 0.01, 128, data=rng.integers(0, 256, (6, 3, 3, 3))),
        TensorSpec("b", (6,), "int32", 0.02 * 0.01, 0, data=rng.integers(-500, 500, 6)),
        TensorSpec("c", (1, 20, 20, 6), "uint8", 0.05, 100),
        TensorSpec("dw", (1, 3, 3, 6), "uint8", 0.02, 120, 3, rng.integers(0, 256, (1, 3, 3, 6))),
        TensorSpec("db", (6,), "int32", 0.05 * 0.02, 0, data=rng.integers(-500, 500, 6)),
        TensorSpec("d", (1, 10, 10, 6), "uint8", 0.06, 90),
        TensorSpec("p", (1, 10, 10, 6), "uint8", 0.06, 90),
        TensorSpec("x2", (1, 10, 10, 2), "uint8", 0.03, 10),
        TensorSpec("cat", (1, 10, 10, 8), "uint8", 0.05, 100),
        TensorSpec("up", (1, 20, 20, 8), "uint8", 0.05, 100),
        TensorSpec("sz", (2,), "int32", data=np.array([20, 20])),
        TensorSpec("fw", (3, 8), "uint8", 0.01, 128, data=rng.integers(0, 256, (3, 8))),
        TensorSpec("fb", (3,), "int32", 0.05 * 0.01, 0, data=rng.integers(-500, 500, 3)),
        TensorSpec("fc", (400, 3), "uint8", 0.1, 128),
        TensorSpec("sm", (400, 3), "uint8", 1 / 256, 0),
    ]
    ops = [
        OpSpec(
            "CONV_2D",
            ["x", "w", "b"],
            ["c"],
            dict(padding="SAME", stride_w=1, stride_h=1, fused_activation_function="RELU"),
        ),
        OpSpec(
            "DEPTHWISE_CONV_2D",
            ["c", "dw", "db"],
            ["d"],
            dict(padding="SAME", stride_w=2, stride_h=2, depth_multiplier=1),
        ),
        OpSpec(
            "AVERAGE_POOL_2D",
            ["d"],
            ["p"],
            dict(padding="SAME", stride_w=1, stride_h=1, filter_width=3, filter_height=3),
        ),
        OpSpec("CONCATENATION", ["p", "x2"], ["cat"], dict(axis=3)),
        OpSpec("RESIZE_BILINEAR", ["cat", "sz"], ["up"], dict(align_corners=False, half_pixel_centers=False)),
        OpSpec("FULLY_CONNECTED", ["up", "fw", "fb"], ["fc"], dict(fused_activation_function="NONE")),
        OpSpec("SOFTMAX", ["fc"], ["sm"], dict(beta=1.0)),
    ]
    return build_model(tensors, ops, inputs=["x", "x2"], outputs=["sm"])


def test_legacy_uint8_graph_matches_reference():
    rng = np.random.default_rng(1)
    ref = assert_exact(
        legacy_uint8_model(), [random_q(rng, (1, 20, 20, 3), "uint8"), random_q(rng, (1, 10, 10, 2), "uint8")]
    )
    assert ref[0].dtype == np.uint8 and ref[0].shape == (400, 3)


def test_int8_io_graph_matches_reference():
    """int8 in and out (no QUANTIZE ops): conv -> leaky relu -> add skip -> mul -> nearest upsample."""
    rng = np.random.default_rng(2)
    s = 0.04
    ws = list(rng.uniform(0.005, 0.02, 4))
    tensors = [
        TensorSpec("x", (1, 12, 12, 4), "int8", s, -3),
        TensorSpec("w", (4, 3, 3, 4), "int8", ws, 0, 0, rng.integers(-127, 128, (4, 3, 3, 4))),
        TensorSpec("b", (4,), "int32", [s * v for v in ws], 0, 0, rng.integers(-500, 500, 4)),
        TensorSpec("c", (1, 12, 12, 4), "int8", 0.05, 2),
        TensorSpec("l", (1, 12, 12, 4), "int8", 0.05, 2),
        TensorSpec("a", (1, 12, 12, 4), "int8", 0.07, -5),
        TensorSpec("k", (1, 1, 1, 4), "int8", 0.01, 0, data=rng.integers(-127, 128, (1, 1, 1, 4))),
        TensorSpec("m", (1, 12, 12, 4), "int8", 0.02, 1),
        TensorSpec("sz", (2,), "int32", data=np.array([24, 24])),
        TensorSpec("y", (1, 24, 24, 4), "int8", 0.02, 1),
    ]
    ops = [
        OpSpec("CONV_2D", ["x", "w", "b"], ["c"], dict(padding="SAME", stride_w=1, stride_h=1), 3),
        OpSpec("LEAKY_RELU", ["c"], ["l"], dict(alpha=0.1), 2),
        OpSpec("ADD", ["l", "x"], ["a"], {}, 2),
        OpSpec("MUL", ["a", "k"], ["m"], {}, 2),
        OpSpec("RESIZE_NEAREST_NEIGHBOR", ["m", "sz"], ["y"], dict(half_pixel_centers=True), 3),
    ]
    model = build_model(tensors, ops, inputs=["x"], outputs=["y"])
    assert_exact(model, [random_q(rng, (1, 12, 12, 4), "int8")])
