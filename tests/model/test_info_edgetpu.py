"""Edge TPU compatibility report: op table, per-op constraints, the compiler's cut, cache fit.

Hand-built graphs pin each rule; the fixture U-Nets check the expected mapping of the real models
(everything up to the last CONV on the TPU; the per-pixel softmax and after on the CPU).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from payload.model.edgetpu import ON_CHIP_CACHE_BYTES, check_op, edgetpu_report
from payload.model.graph import Graph, Operator, Quantization, Tensor

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "models"


def q(scale=0.05, zp=0) -> Quantization:
    return Quantization(np.array([scale], np.float32), np.array([zp], np.int64))


class G:
    """A tiny graph builder: tensors by name, ops in order."""

    def __init__(self) -> None:
        self.tensors: list[Tensor] = []
        self.ops: list[Operator] = []
        self.names: dict[str, int] = {}

    def t(self, name, shape, dtype=np.int8, data=None, sig=None, quant=True) -> str:
        i = len(self.tensors)
        if data is not None:
            data = np.asarray(data).astype(dtype).reshape(shape)
        self.tensors.append(Tensor(i, name, tuple(shape), np.dtype(dtype), q() if quant else None, data, sig))
        self.names[name] = i
        return name

    def op(self, code, ins, outs, version=1, **options) -> None:
        idx = tuple(self.names[n] if n is not None else -1 for n in ins)
        out = tuple(self.names[n] for n in outs)
        self.ops.append(Operator(len(self.ops), code, version, idx, out, options))

    def graph(self, inputs=("x",), outputs=None) -> Graph:
        outs = outputs or (self.ops[-1].outputs[0],)
        outs = tuple(self.names[o] if isinstance(o, str) else o for o in outs)
        return Graph(self.tensors, self.ops, tuple(self.names[n] for n in inputs), outs)


def conv_graph(**conv_options) -> Graph:
    g = G()
    g.t("x", (1, 8, 8, 4))
    g.t("w", (4, 3, 3, 4), data=np.ones(144))
    g.t("b", (4,), np.int32, data=np.zeros(4))
    g.t("y", (1, 8, 8, 4))
    opts = {"padding": "SAME", "stride_w": 1, "stride_h": 1, "dilation_w_factor": 1,
            "dilation_h_factor": 1, "fused_activation_function": "NONE"} | conv_options  # fmt: skip
    g.op("CONV_2D", ["x", "w", "b"], ["y"], 3, **opts)
    return g.graph()


def test_supported_conv_maps_with_its_parameters():
    r = edgetpu_report(conv_graph())
    assert r.cut_index is None and r.fully_mapped
    assert [o.on_tpu for o in r.ops] == [True]
    assert r.parameter_bytes == 144 + 16  # int8 weights + int32 bias
    assert r.fits_cache


def test_unequal_dilation_is_refused():
    r = edgetpu_report(conv_graph(dilation_w_factor=2, dilation_h_factor=1))
    assert r.ops[0].reason == "dilation differs in x (2) and y (1)"
    assert r.cut_index == 0 and r.mapped_ops == 0 and r.parameter_bytes == 0


def test_the_first_unsupported_op_cuts_the_graph():
    """LEAKY_RELU is not in the table: it and every op after it (even supported) go to the CPU."""
    g = G()
    g.t("x", (1, 8, 8, 4))
    g.t("a", (1, 8, 8, 4))
    g.t("b", (1, 8, 8, 4))
    g.t("c", (1, 4, 4, 4))
    g.t("d", (1, 4, 4, 4))
    g.op("RELU", ["x"], ["a"])
    g.op("LEAKY_RELU", ["a"], ["b"], alpha=0.2)
    g.op("MAX_POOL_2D", ["b"], ["c"], fused_activation_function="NONE")
    g.op("RELU", ["c"], ["d"])
    r = edgetpu_report(g.graph())
    assert r.cut_index == 1
    assert [(o.opcode, o.supported, o.on_tpu) for o in r.ops] == [
        ("RELU", True, True),
        ("LEAKY_RELU", False, False),
        ("MAX_POOL_2D", True, False),
        ("RELU", True, False),
    ]
    assert "not in the Edge TPU op table" in r.ops[1].reason
    assert (r.mapped_ops, r.cpu_ops) == (1, 3)


def single(code, in_shape, out_shape, extra=(), dtype=np.int8, sig=None, **options):
    g = G()
    g.t("x", in_shape, dtype, sig=sig)
    for name, shape, data, dt in extra:
        g.t(name, shape, dt, data=data)
    g.t("y", out_shape, dtype)
    g.op(code, ["x", *[e[0] for e in extra]], ["y"], **options)
    graph = g.graph()
    return check_op(graph.operators[0], graph)[0]


@pytest.mark.parametrize(
    ("case", "reason"),
    [
        (lambda: single("MAX_POOL_2D", (1, 8, 8, 4), (1, 4, 4, 4), fused_activation_function="RELU"),
         "fused activation RELU not allowed on MAX_POOL_2D"),
        (lambda: single("AVERAGE_POOL_2D", (1, 8, 8, 4), (1, 4, 4, 4), fused_activation_function="RELU6"),
         "fused activation RELU6 not allowed on AVERAGE_POOL_2D"),
        (lambda: single("SOFTMAX", (1, 8, 8, 2), (1, 8, 8, 2), beta=1.0),
         "input [1, 8, 8, 2] is not 1-D (a per-pixel softmax stays on the CPU)"),
        (lambda: single("SOFTMAX", (1, 20000), (1, 20000), beta=1.0),
         "input has 20000 elements (at most 16000)"),
        (lambda: single("PRELU", (1, 8, 8, 4), (1, 8, 8, 4), [("alpha", (1, 8, 4), np.ones(32), np.int8)]),
         "alpha shape [1, 8, 4] is not effectively 1-D (use shared_axes=[1,2])"),
        (lambda: single("FULLY_CONNECTED", (2, 16), (2, 10),
                        [("w", (10, 16), np.ones(160), np.int8), ("b", (10,), np.zeros(10), np.int32)]),
         "output [2, 10] is not 1-D"),
        (lambda: single("DEQUANTIZE", (1, 4), (1, 4)), "DEQUANTIZE is not supported on the Edge TPU"),
        (lambda: single("TILE", (1, 4), (1, 8)), "TILE is not in the Edge TPU op table"),
        (lambda: single("RELU", (2, 8, 8, 4), (2, 8, 8, 4)),
         "tensor 'x' shape [2, 8, 8, 4]: only the 3 innermost dims may be > 1 (batch 1)"),
        (lambda: single("RELU", (1, 8, 8, 4), (1, 8, 8, 4), sig=(-1, 8, 8, 4)),
         "tensor 'x' has a dynamic shape [-1, 8, 8, 4]"),
        (lambda: single("RELU", (1, 4), (1, 4), dtype=np.float32),
         "tensor 'x' is float32; the Edge TPU runs 8-bit tensors only"),
        (lambda: single("PAD", (1, 4, 4, 2), (3, 4, 4, 2), [("p", (4, 2), [1, 1] + [0] * 6, np.int32)]),
         "tensor 'y' shape [3, 4, 4, 2]: only the 3 innermost dims may be > 1 (batch 1)"),
    ],
)  # fmt: skip
def test_op_constraints(case, reason):
    assert case() == reason


@pytest.mark.parametrize(
    "case",
    [
        lambda: single("SOFTMAX", (1, 10), (1, 10), beta=1.0),
        lambda: single("PRELU", (1, 8, 8, 4), (1, 8, 8, 4), [("alpha", (1, 1, 4), np.ones(4), np.int8)]),
        lambda: single("FULLY_CONNECTED", (1, 16), (1, 10),
                       [("w", (10, 16), np.ones(160), np.int8), ("b", (10,), np.zeros(10), np.int32)]),
        lambda: single("MAX_POOL_2D", (1, 8, 8, 4), (1, 4, 4, 4), fused_activation_function="NONE"),
        lambda: single("LOGISTIC", (1, 8, 8, 1), (1, 8, 8, 1)),
        lambda: single("QUANTIZE", (1, 8, 8, 1), (1, 8, 8, 1), dtype=np.uint8),
    ],
)  # fmt: skip
def test_ops_that_map(case):
    assert case() == ""


def test_a_compiled_model_is_recognised():
    g = G()
    g.t("x", (1, 8, 8, 1), np.uint8)
    g.t("y", (1, 8, 8, 2), np.uint8)
    g.t("z", (1, 8, 8, 2), np.uint8)
    g.op("CUSTOM", ["x"], ["y"], custom_code="edgetpu-custom-op")
    g.op("SOFTMAX", ["y"], ["z"], 2, beta=1.0)
    r = edgetpu_report(g.graph())
    assert r.ops[0].on_tpu and r.ops[0].warnings == ("already compiled: an Edge TPU subgraph",)
    assert r.cut_index == 1


def test_dynamic_model_input_maps_nothing():
    g = G()
    g.t("x", (1, 8, 8, 4), sig=(-1, 8, 8, 4))
    g.t("y", (1, 8, 8, 4))
    g.op("RELU", ["x"], ["y"])
    r = edgetpu_report(g.graph())
    assert r.model_issues == ("model input: tensor 'x' has a dynamic shape [-1, 8, 8, 4]",)
    assert r.cut_index == 0 and r.mapped_ops == 0 and not r.fully_mapped


def test_parameters_beyond_the_cache_are_flagged():
    g = G()
    n = 3 * 1024 * 1024
    g.t("x", (1, 1024))
    g.t("w", (n // 1024, 1024), data=np.zeros(n))
    g.t("b", (n // 1024,), np.int32, data=np.zeros(n // 1024))
    g.t("y", (1, n // 1024))
    g.op("FULLY_CONNECTED", ["x", "w", "b"], ["y"], weights_format="DEFAULT",
         fused_activation_function="NONE")  # fmt: skip
    g.t("w2", (n // 1024, 3 * 1024), data=np.zeros(3 * n))
    g.t("b2", (n // 1024,), np.int32, data=np.zeros(n // 1024))
    g.t("z", (1, n // 1024))
    g.op("FULLY_CONNECTED", ["x", "w2", "b2"], ["z"], weights_format="DEFAULT",
         fused_activation_function="NONE")  # fmt: skip
    r = edgetpu_report(g.graph(outputs=("y", "z")))
    assert r.cut_index is None
    assert r.parameter_bytes == 4 * n + 2 * 4 * (n // 1024)
    assert r.parameter_bytes > ON_CHIP_CACHE_BYTES and not r.fits_cache
    d = r.to_dict()
    assert d["fits_cache"] is False and d["cache_bytes"] == 8 * 1024 * 1024


def test_paper_unet_maps_up_to_the_softmax():
    from payload.model.reader import load_model

    g = load_model(FIXTURES / "unet_paper.tflite")
    r = edgetpu_report(g)
    codes = [op.opcode for op in g.operators]
    cut = codes.index("SOFTMAX")
    assert r.cut_index == cut
    assert codes[cut - 1] == "CONV_2D"
    assert all(o.on_tpu for o in r.ops[:cut]) and not any(o.on_tpu for o in r.ops[cut:])
    assert r.ops[cut].reason.startswith("input [1, 512, 512, 2] is not 1-D")
    assert r.ops[-1].opcode == "QUANTIZE" and r.ops[-1].supported and not r.ops[-1].on_tpu
    assert 0 < r.parameter_bytes < ON_CHIP_CACHE_BYTES


def test_logistic_unet_maps_entirely():
    from payload.model.reader import load_model

    r = edgetpu_report(load_model(FIXTURES / "unet_logistic.tflite"))
    assert r.fully_mapped and r.cpu_ops == 0
