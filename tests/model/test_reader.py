"""The .tflite reader: what it fills in, the opcode rule, and rejection of everything else with ModelError."""

from __future__ import annotations

import time

import numpy as np
import pytest
from tflite_builder import OpSpec, TensorSpec, build_model, single_op_model

from payload.errors import ModelError
from payload.model.ops import prepare
from payload.model.reader import load_model, parse_model


def conv_model(**over) -> bytes:
    rng = np.random.default_rng(0)
    x = TensorSpec(
        "input", (1, 8, 8, 3), over.get("dtype", "int8"), 0.02, -1, shape_signature=over.get("sig")
    )
    w = TensorSpec(
        "weights", (4, 3, 3, 3), "int8", [0.01, 0.02, 0.03, 0.04], 0, 0, rng.integers(-127, 128, (4, 3, 3, 3))
    )
    b = TensorSpec("bias", (4,), "int32", [2e-4, 4e-4, 6e-4, 8e-4], 0, 0, np.array([1, -2, 3, -4]))
    y = TensorSpec("output", (1, 4, 4, 4), over.get("dtype", "int8"), 0.05, 2)
    return single_op_model(
        over.get("opcode", "CONV_2D"),
        [x, w, b],
        [y],
        dict(padding="SAME", stride_w=2, stride_h=2, fused_activation_function="RELU6"),
        version=over.get("version", 3),
    )


def unet_like_model() -> bytes:
    """QUANTIZE -> CONV -> PRELU -> MAX_POOL -> TRANSPOSE_CONV -> CONCAT -> CONV -> SOFTMAX -> QUANTIZE."""
    rng = np.random.default_rng(1)
    s = 0.03

    def w(name, shape, ch):
        return TensorSpec(
            name, shape, "int8", list(rng.uniform(0.005, 0.02, ch)), 0, 0, rng.integers(-127, 128, shape)
        )

    def b(name, ch, wt):
        return TensorSpec(name, (ch,), "int32", [s * v for v in wt.scale], 0, 0, rng.integers(-500, 500, ch))

    w1, w2, w3 = w("w1", (4, 3, 3, 1), 4), w("w2", (4, 2, 2, 4), 4), w("w3", (2, 1, 1, 8), 2)
    tensors = [
        TensorSpec("image", (1, 8, 8, 1), "uint8", s, 128),
        TensorSpec("q", (1, 8, 8, 1), "int8", s, 0),
        w1,
        b("b1", 4, w1),
        TensorSpec("c1", (1, 8, 8, 4), "int8", s, 1),
        TensorSpec("alpha", (1, 1, 4), "int8", 0.2 / 127, 0, data=np.full((1, 1, 4), 127)),
        TensorSpec("p1", (1, 8, 8, 4), "int8", s, 1),
        TensorSpec("m1", (1, 4, 4, 4), "int8", s, 1),
        TensorSpec("oshape", (4,), "int32", data=np.array([1, 8, 8, 4])),
        w2,
        b("b2", 4, w2),
        TensorSpec("t1", (1, 8, 8, 4), "int8", s, 1),
        TensorSpec("cat", (1, 8, 8, 8), "int8", s, 1),
        w3,
        b("b3", 2, w3),
        TensorSpec("logits", (1, 8, 8, 2), "int8", 0.1, 0),
        TensorSpec("probs", (1, 8, 8, 2), "int8", 1 / 256, -128),
        TensorSpec("out", (1, 8, 8, 2), "uint8", 1 / 256, 0),
    ]
    same = dict(padding="SAME", stride_w=1, stride_h=1)
    ops = [
        OpSpec("QUANTIZE", ["image"], ["q"]),
        OpSpec("CONV_2D", ["q", "w1", "b1"], ["c1"], same, 3),
        OpSpec("PRELU", ["c1", "alpha"], ["p1"]),
        OpSpec(
            "MAX_POOL_2D",
            ["p1"],
            ["m1"],
            dict(padding="VALID", stride_w=2, stride_h=2, filter_width=2, filter_height=2),
            2,
        ),
        OpSpec(
            "TRANSPOSE_CONV",
            ["oshape", "w2", "m1", "b2"],
            ["t1"],
            dict(padding="SAME", stride_w=2, stride_h=2),
            3,
        ),
        OpSpec("CONCATENATION", ["t1", "p1"], ["cat"], dict(axis=3), 2),
        OpSpec("CONV_2D", ["cat", "w3", "b3"], ["logits"], same, 3),
        OpSpec("SOFTMAX", ["logits"], ["probs"], dict(beta=1.0), 2),
        OpSpec("QUANTIZE", ["probs"], ["out"]),
    ]
    return build_model(tensors, ops, inputs=["image"], outputs=["out"])


def test_loads_tensors_operators_and_options():
    g = load_model(conv_model())
    assert [t.name for t in g.input_tensors()] == ["input"]
    assert [t.name for t in g.output_tensors()] == ["output"]
    (op,) = g.operators
    assert (op.opcode, op.version, op.index) == ("CONV_2D", 3, 0)
    assert op.options["padding"] == "SAME"
    assert op.options["fused_activation_function"] == "RELU6"
    assert (op.options["stride_w"], op.options["stride_h"]) == (2, 2)
    assert op.options["dilation_w_factor"] == 1
    w = g.tensors[op.inputs[1]]
    assert w.is_constant and w.data.dtype == np.int8 and w.data.shape == (4, 3, 3, 3)
    assert w.quant.per_channel and w.quant.axis == 0
    np.testing.assert_allclose(w.quant.scale, [0.01, 0.02, 0.03, 0.04], rtol=1e-6)
    bias = g.tensors[op.inputs[2]]
    assert bias.data.dtype == np.int32 and bias.data.tolist() == [1, -2, 3, -4]
    x = g.tensors[op.inputs[0]]
    assert x.dtype == np.int8 and x.shape == (1, 8, 8, 3) and x.quant.scalar[1] == -1
    assert not x.is_constant


def test_loads_from_path_and_unet_like_graph(tmp_path):
    p = tmp_path / "m.tflite"
    p.write_bytes(unet_like_model())
    g = load_model(p)
    assert [op.opcode for op in g.operators] == [
        "QUANTIZE",
        "CONV_2D",
        "PRELU",
        "MAX_POOL_2D",
        "TRANSPOSE_CONV",
        "CONCATENATION",
        "CONV_2D",
        "SOFTMAX",
        "QUANTIZE",
    ]
    for op in g.operators:
        prepare(op, g)


def test_unet_like_graph_runs_exactly():
    from tflite_builder import assert_exact, random_q

    assert_exact(unet_like_model(), [random_q(np.random.default_rng(2), (1, 8, 8, 1), "uint8")])


def test_opcode_rule_takes_max_of_builtin_and_deprecated_code():
    """GELU is stored as deprecated 127 / builtin 150; pre-2.4 files have builtin 0 and the real code."""
    t = [TensorSpec("x", (1, 4), "int8", 0.1, 0), TensorSpec("y", (1, 4), "int8", 0.1, 0)]
    gelu = build_model(t, [OpSpec("GELU", ["x"], ["y"], deprecated_code=127)])
    assert parse_model(gelu).operators[0].opcode == "GELU"
    with pytest.raises(ModelError, match="GELU"):
        load_model(gelu)
    legacy = build_model(t, [OpSpec("RELU", ["x"], ["y"], builtin_code=0)])
    assert load_model(legacy).operators[0].opcode == "RELU"


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (b"", "empty"),
        (b"\x10\x00\x00\x00TFL", "truncated"),
        (b"\x10\x00\x00\x00XXXX" + bytes(64), "identifier"),
        (bytes(np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8)), "identifier"),
    ],
)
def test_rejects_garbage(data, message):
    with pytest.raises(ModelError, match=message):
        load_model(data)


def test_rejects_truncated_model():
    m = conv_model()
    for cut in (8, 16, len(m) // 3, len(m) // 2, len(m) - 40):
        with pytest.raises(ModelError):
            load_model(m[:cut])


def test_rejects_random_bytes_with_valid_identifier():
    rng = np.random.default_rng(3)
    for _ in range(200):
        body = bytearray(rng.integers(0, 256, int(rng.integers(8, 2000)), dtype=np.uint8).tobytes())
        body[4:8] = b"TFL3"
        with pytest.raises(ModelError):
            load_model(bytes(body))


def test_rejects_bit_flipped_root_offset():
    m = bytearray(conv_model())
    m[3] ^= 0x40  # root table offset now points ~1 GB past the end
    with pytest.raises(ModelError, match="root table"):
        load_model(bytes(m))


def test_missing_file_is_a_model_error(tmp_path):
    with pytest.raises(ModelError, match="cannot read"):
        load_model(tmp_path / "nope.tflite")


def test_rejects_dynamic_shape():
    with pytest.raises(ModelError, match=r"'input'.*dynamic shape"):
        load_model(conv_model(sig=(-1, 8, 8, 3)))


def test_rejects_float_ops():
    rng = np.random.default_rng(0)
    m = single_op_model(
        "CONV_2D",
        [
            TensorSpec("x", (1, 4, 4, 1), "float32"),
            TensorSpec("w", (1, 1, 1, 1), "float32", data=rng.random((1, 1, 1, 1))),
        ],
        [TensorSpec("y", (1, 4, 4, 1), "float32")],
        dict(padding="SAME", stride_w=1, stride_h=1),
    )
    with pytest.raises(ModelError, match=r"op 0 CONV_2D.*float"):
        load_model(m)


def test_rejects_int16_activations():
    t = [
        TensorSpec("a", (1, 4), "int16", 0.1, 0),
        TensorSpec("b", (1, 4), "int16", 0.1, 0),
        TensorSpec("y", (1, 4), "int16", 0.1, 0),
    ]
    with pytest.raises(ModelError, match=r"op 0 ADD.*int16.*8-bit"):
        load_model(build_model(t, [OpSpec("ADD", ["a", "b"], ["y"])]))


@pytest.mark.parametrize("opcode", ["SQUARED_DIFFERENCE", "TILE"])
def test_rejects_unsupported_op(opcode):
    t = [
        TensorSpec("a", (1, 4), "int8", 0.1, 0),
        TensorSpec("b", (2,), "int32", data=np.array([1, 2])),
        TensorSpec("y", (1, 8), "int8", 0.1, 0),
    ]
    with pytest.raises(ModelError, match=rf"op 0 {opcode}.*not supported"):
        load_model(build_model(t, [OpSpec(opcode, ["a", "b"], ["y"])]))


def test_rejects_unsupported_version():
    with pytest.raises(ModelError, match=r"op 0 CONV_2D: version 99"):
        load_model(conv_model(version=99))


def test_prepare_rejects_inconsistent_output_shape():
    t = [TensorSpec("x", (1, 8, 8, 1), "int8", 0.1, 0), TensorSpec("y", (1, 5, 5, 1), "int8", 0.1, 0)]
    g = load_model(
        build_model(
            t,
            [
                OpSpec(
                    "MAX_POOL_2D",
                    ["x"],
                    ["y"],
                    dict(padding="VALID", stride_w=2, stride_h=2, filter_width=2, filter_height=2),
                )
            ],
        )
    )
    with pytest.raises(ModelError, match=r"op 0 MAX_POOL_2D: output shape"):
        prepare(g.operators[0], g)


def _mutate(rng: np.random.Generator, base: bytes, donors: list[bytes]) -> bytes:
    m = bytearray(base)
    if len(m) < 16:
        return bytes(m + rng.integers(0, 256, 16, dtype=np.uint8).tobytes())
    kind = int(rng.integers(6))
    if kind == 0:  # byte flips
        for _ in range(int(rng.integers(1, 9))):
            m[int(rng.integers(len(m)))] ^= 1 << int(rng.integers(8))
    elif kind == 1:  # truncation
        m = m[: int(rng.integers(0, len(m)))]
    elif kind == 2:  # splice a piece of another model in
        d = donors[int(rng.integers(len(donors)))]
        a, n = int(rng.integers(len(d))), int(rng.integers(1, 200))
        at = int(rng.integers(len(m)))
        m[at : at + n] = d[a : a + n]
    elif kind == 3:  # hostile 32-bit values (huge counts / offsets)
        for _ in range(int(rng.integers(1, 4))):
            at = int(rng.integers(0, len(m) - 4)) & ~3
            m[at : at + 4] = int(rng.choice([0xFFFFFFFF, 0x7FFFFFFF, 0x80000000, 0x10000, 1])).to_bytes(
                4, "little"
            )
    elif kind == 4:  # insert or delete bytes
        at = int(rng.integers(len(m)))
        if rng.integers(2):
            m[at:at] = rng.integers(0, 256, int(rng.integers(1, 16)), dtype=np.uint8).tobytes()
        else:
            del m[at : at + int(rng.integers(1, 16))]
    else:  # random byte overwrite of a region
        at = int(rng.integers(len(m)))
        n = int(rng.integers(1, 64))
        m[at : at + n] = rng.integers(0, 256, len(m[at : at + n]), dtype=np.uint8).tobytes()
    return bytes(m)


def _run_small(g, kernels, rng) -> None:
    """Execute a loaded mutant on random inputs: every op must produce its tensor's shape and dtype."""
    if any(int(np.prod(t.shape)) > 100_000 for t in g.tensors):
        return
    vals = {t.index: t.data for t in g.tensors if t.data is not None}
    for i in g.inputs:
        t = g.tensors[i]
        if t.dtype == np.float32:
            vals[i] = rng.random(t.shape).astype(np.float32)
        else:
            vals[i] = rng.integers(0, 256, t.shape).astype(np.uint8).view(t.dtype)
    for op, kernel in zip(g.operators, kernels, strict=True):
        outs = kernel([vals[j] if j != -1 else None for j in op.inputs])
        for j, o in zip(op.outputs, outs, strict=True):
            t = g.tensors[j]
            assert o.shape == tuple(t.shape) and o.dtype == t.dtype, (op.index, op.opcode, o.shape, t.shape)
            vals[j] = o


def test_fuzz_10000_mutated_models_give_graph_or_model_error():
    """Every mutated model loads, prepares and runs, or raises ModelError; no other exception, no hang."""
    bases = [conv_model(), unet_like_model()]
    rng = np.random.default_rng(20261213)
    outcomes = {"graph": 0, "model_error": 0}
    slowest = 0.0
    start = time.perf_counter()
    for i in range(10_000):
        data = _mutate(rng, bases[i % len(bases)], bases)
        t0 = time.perf_counter()
        try:
            g = load_model(data)
            kernels = [prepare(op, g) for op in g.operators]
            outcomes["graph"] += 1
            _run_small(g, kernels, rng)
        except ModelError:
            outcomes["model_error"] += 1
        except Exception as exc:  # pragma: no cover - this is the failure being tested for
            pytest.fail(f"mutation {i}: {type(exc).__name__}: {exc}")
        slowest = max(slowest, time.perf_counter() - t0)
    elapsed = time.perf_counter() - start
    assert outcomes["graph"] > 0 and outcomes["model_error"] > 0, outcomes
    assert slowest < 5.0, f"one load took {slowest:.2f} s"
    assert elapsed < 120, f"fuzz took {elapsed:.0f} s"
