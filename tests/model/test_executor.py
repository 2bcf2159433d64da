"""Executor: dataflow validation, op order, buffer plan (lifetimes), preserve_all, errors.

Kernels here are injected toy functions so the executor's own logic is tested in isolation; the
real kernels run through it in test_whole_model.py.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from payload.errors import InputError, ModelError
from payload.model.checks import check_dataflow
from payload.model.executor import Executor, plan_buffers
from payload.model.graph import Graph, Operator, Quantization, Tensor

Q = Quantization(np.array([0.5], np.float32), np.array([0], np.int64))


def tensor(i: int, name: str, shape=(1, 4), dtype=np.int8, data=None) -> Tensor:
    return Tensor(i, name, tuple(shape), np.dtype(dtype), Q, data)


def chain_graph() -> Graph:
    """x -> ADD(+c) -> a -> NEG -> b -> ADD(a + b) -> y: `a` lives until the last op."""
    c = np.full((1, 4), 3, np.int8)
    tensors = [
        tensor(0, "x"),
        tensor(1, "c", data=c),
        tensor(2, "a"),
        tensor(3, "b"),
        tensor(4, "y"),
    ]
    ops = [
        Operator(0, "ADD", 1, (0, 1), (2,)),
        Operator(1, "NEG", 1, (2,), (3,)),
        Operator(2, "ADD", 1, (2, 3), (4,)),
    ]
    return Graph(tensors, ops, inputs=(0,), outputs=(4,))


def toy_prepare(op: Operator, graph: Graph):
    """Toy int8 kernels; records the call order on the graph for the order test."""
    order = graph.metadata.setdefault("order", [])

    def add(inputs):
        order.append(op.index)
        return [(inputs[0].astype(np.int16) + inputs[1]).clip(-128, 127).astype(np.int8)]

    def neg(inputs):
        order.append(op.index)
        return [(-inputs[0].astype(np.int16)).clip(-128, 127).astype(np.int8)]

    return {"ADD": add, "NEG": neg}[op.opcode]


def test_runs_ops_in_order_and_returns_outputs_by_name():
    g = chain_graph()
    ex = Executor(g, prepare=toy_prepare)
    x = np.array([[1, -2, 5, 100]], np.int8)
    out = ex.run({"x": x})
    a = np.clip(x.astype(int) + 3, -128, 127)
    expected = np.clip(a - a, -128, 127)  # a + (-a)
    assert list(out) == ["y"]
    np.testing.assert_array_equal(out["y"], expected)
    assert g.metadata["order"] == [0, 1, 2]
    # list, index-keyed and bare-array inputs mean the same
    np.testing.assert_array_equal(ex.run([x])["y"], expected)
    np.testing.assert_array_equal(ex.run({0: x})["y"], expected)
    np.testing.assert_array_equal(ex.run(x)["y"], expected)


def test_plan_releases_each_tensor_after_its_last_reader():
    plan = plan_buffers(chain_graph())
    # `x` dies after op 0, `a` and `b` after op 2; the output `y` is never released.
    assert plan.release_after == ((0,), (), (2, 3))
    # peak: at op 2, a, b and y are live (3 x 4 bytes); x is gone by then.
    assert plan.peak_bytes == 12
    assert plan.total_bytes == 16


def test_executor_holds_no_frame_between_runs_unless_preserving():
    g = chain_graph()
    ex = Executor(g, prepare=toy_prepare)
    ex.run([np.zeros((1, 4), np.int8)])
    with pytest.raises(KeyError):
        ex.tensor(2)
    np.testing.assert_array_equal(ex.tensor(1), g.tensors[1].data)  # constants stay bound

    keep = Executor(chain_graph(), prepare=toy_prepare, preserve_all=True)
    x = np.array([[1, 2, 3, 4]], np.int8)
    keep.run([x])
    inter = keep.intermediates()
    assert sorted(inter) == [0, 2, 3, 4]
    np.testing.assert_array_equal(inter[2], x + 3)
    np.testing.assert_array_equal(keep.tensor(3), -(x + 3))


def test_profile_records_one_time_per_op():
    ex = Executor(chain_graph(), prepare=toy_prepare, profile=True)
    ex.run([np.zeros((1, 4), np.int8)])
    table = ex.profile_table()
    assert [label for label, _ in table] == ["op 0 ADD v1", "op 1 NEG v1", "op 2 ADD v1"]
    assert all(ms >= 0 for _, ms in table)


@pytest.mark.parametrize(
    ("value", "message"),
    [
        (np.zeros((1, 4), np.uint8), "wants int8[1, 4], got uint8[1, 4]"),
        (np.zeros((4,), np.int8), "wants int8[1, 4], got int8[4]"),
    ],
)
def test_input_dtype_and_shape_are_checked(value, message):
    ex = Executor(chain_graph(), prepare=toy_prepare)
    with pytest.raises(InputError, match=message.replace("[", r"\[")):
        ex.run([value])


def test_input_names_and_counts_are_checked():
    ex = Executor(chain_graph(), prepare=toy_prepare)
    with pytest.raises(InputError, match="unknown model input 'nope'"):
        ex.run({"nope": np.zeros((1, 4), np.int8)})
    with pytest.raises(InputError, match="takes 1 input"):
        ex.run([np.zeros((1, 4), np.int8)] * 2)
    with pytest.raises(InputError, match="'x' not given"):
        ex.run({})


def test_graph_reading_an_unwritten_tensor_is_rejected():
    g = chain_graph()
    g.operators[0], g.operators[1] = g.operators[1], g.operators[0]  # NEG now reads `a` too early
    with pytest.raises(ModelError, match="reads tensor 2 'a' before any op writes it"):
        check_dataflow(g)


def test_graph_with_bad_indices_is_rejected():
    g = chain_graph()
    g.operators[2] = Operator(2, "ADD", 1, (2, 9), (4,))
    with pytest.raises(ModelError, match="op 2 ADD v1: input tensor index 9 out of range"):
        Executor(g, prepare=toy_prepare)
    g = chain_graph()
    g.operators[0] = Operator(0, "ADD", 1, (0, 1), (1,))
    with pytest.raises(ModelError, match="writes constant tensor 1 'c'"):
        check_dataflow(g)


def test_kernel_output_not_matching_the_model_is_a_model_error():
    def bad_prepare(op, graph):
        return lambda inputs: [np.zeros((2, 2), np.int8)]

    ex = Executor(chain_graph(), prepare=bad_prepare)
    with pytest.raises(ModelError, match=r"op 0 ADD v1: output 'a' came out int8\[2, 2\]"):
        ex.run([np.zeros((1, 4), np.int8)])


def test_prepare_failure_becomes_a_model_error_naming_the_op():
    def failing(op, graph):
        if op.opcode == "NEG":
            raise ValueError("stride 0")
        return toy_prepare(op, graph)

    with pytest.raises(ModelError, match="op 1 NEG v1: cannot prepare: ValueError: stride 0"):
        Executor(chain_graph(), prepare=failing)


def test_default_prepare_refuses_ops_outside_the_kernel_table():
    g = chain_graph()
    g.operators[1] = Operator(1, "NOT_AN_OP", 1, (2,), (3,))
    with pytest.raises(ModelError, match="op 1 NOT_AN_OP: operator NOT_AN_OP is not supported"):
        Executor(g)


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_plan_never_releases_a_tensor_that_is_read_later(data):
    """Random DAGs: a tensor is released exactly after its last reader, outputs never."""
    n_ops = data.draw(st.integers(1, 12))
    tensors = [tensor(0, "in")]
    ops = []
    for k in range(n_ops):
        avail = list(range(len(tensors)))
        ins = tuple(data.draw(st.lists(st.sampled_from(avail), min_size=1, max_size=3)))
        out = len(tensors)
        tensors.append(tensor(out, f"t{out}", shape=(1, data.draw(st.integers(1, 5)))))
        ops.append(Operator(k, "X", 1, ins, (out,)))
    outputs = (len(tensors) - 1,)
    g = Graph(tensors, ops, inputs=(0,), outputs=outputs)
    plan = plan_buffers(g)
    released_at = {i: k for k, rel in enumerate(plan.release_after) for i in rel}
    for i in range(len(tensors)):
        readers = [k for k, op in enumerate(ops) if i in op.inputs]
        if i in outputs:
            assert i not in released_at
        elif readers:
            assert released_at[i] == max(readers)
        else:  # written, never read: freed right after its writer
            writer = [k for k, op in enumerate(ops) if i in op.outputs]
            assert released_at.get(i) == (writer[0] if writer else None)
    assert plan.peak_bytes <= plan.total_bytes


def relu_graph(channels: int = 3, alpha=None) -> Graph:
    x = Tensor(0, "x", (1, 5, 7, channels), np.dtype(np.int8), Q)
    alpha = np.arange(channels, dtype=np.int8)[None, None] if alpha is None else alpha
    a = Tensor(1, "alpha", (1, 1, channels), np.dtype(np.int8), Q, alpha)
    y = Tensor(2, "y", (1, 5, 7, channels), np.dtype(np.int8), Q)
    return Graph([x, a, y], [Operator(0, "PRELU", 1, (0, 1), (2,))], inputs=(0,), outputs=(2,))


def toy_prelu(op, graph):
    """A per-channel elementwise op, as PRELU is: negative values scaled by (alpha + 1) / 4."""

    def run(inputs):
        x, a = inputs[0].astype(np.int16), inputs[1].astype(np.int16)
        return [np.where(x >= 0, x, (x * (a + 1)) // 4).clip(-128, 127).astype(np.int8)]

    return run


@settings(max_examples=30, deadline=None)
@given(st.integers(1, 6), st.integers(0, 2**32 - 1))
def test_prelu_with_per_channel_alpha_becomes_an_exact_lookup_table(channels, seed):
    rng = np.random.default_rng(seed)
    g = relu_graph(channels, rng.integers(-128, 128, (1, 1, channels)).astype(np.int8))
    fast = Executor(g)
    slow = Executor(g, lookup_tables=False)
    assert fast.lut_ops == [0] and slow.lut_ops == []
    x = rng.integers(-128, 128, (1, 5, 7, channels), dtype=np.int8)
    np.testing.assert_array_equal(fast.run([x])["y"], slow.run([x])["y"])


def test_injected_kernels_run_as_given():
    """Tables are built by the numpy ops from their own kernel; an injected kernel is never replaced."""
    g = relu_graph(2)
    ex = Executor(g, prepare=toy_prelu)
    assert ex.lut_ops == []
    x = np.full((1, 5, 7, 2), -8, np.int8)
    np.testing.assert_array_equal(ex.run([x])["y"], toy_prelu(None, g)([x, g.tensors[1].data])[0])


def _unary_graph(opcode: str, dtype_in, dtype_out, q_out, options=None) -> Graph:
    zp_in = np.array([-7 if dtype_in == np.int8 else 120], np.int64)
    x = Tensor(0, "x", (1, 16, 16, 3), np.dtype(dtype_in), Quantization(np.array([0.031], np.float32), zp_in))
    y = Tensor(1, "y", (1, 16, 16, 3), np.dtype(dtype_out), q_out)
    return Graph([x, y], [Operator(0, opcode, 1, (0,), (1,), options or {})], inputs=(0,), outputs=(1,))


Q_OUT = Quantization(np.array([0.017], np.float32), np.array([-90], np.int64))
Q_SIG = Quantization(np.array([1 / 256], np.float32), np.array([-128], np.int64))


@pytest.mark.parametrize(
    ("opcode", "dtype_in", "dtype_out", "q_out", "options"),
    [
        ("RELU", np.int8, np.int8, Q_OUT, None),
        ("RELU6", np.int8, np.int8, Q_OUT, None),
        ("RELU_N1_TO_1", np.int8, np.int8, Q_OUT, None),
        ("LEAKY_RELU", np.int8, np.int8, Q_OUT, {"alpha": 0.3}),
        ("LOGISTIC", np.int8, np.int8, Q_SIG, None),
        ("QUANTIZE", np.uint8, np.int8, Q_OUT, None),
        ("QUANTIZE", np.int8, np.int8, Q_OUT, None),
    ],
)
def test_unary_8bit_ops_run_as_tables_equal_to_their_kernel_on_every_value(
    opcode, dtype_in, dtype_out, q_out, options
):
    g = _unary_graph(opcode, dtype_in, dtype_out, q_out, options)
    fast, slow = Executor(g), Executor(g, lookup_tables=False)
    assert fast.lut_ops == [0] and slow.lut_ops == []
    values = np.arange(256, dtype=np.uint8).view(dtype_in).reshape(1, 16, 16, 1).repeat(3, axis=3)
    np.testing.assert_array_equal(fast.run([values])["y"], slow.run([values])["y"])


def test_prelu_with_a_non_constant_alpha_is_not_tabled():
    x = Tensor(0, "x", (1, 4, 4, 2), np.dtype(np.int8), Q)
    a = Tensor(1, "alpha", (1, 4, 4, 2), np.dtype(np.int8), Q)
    y = Tensor(2, "y", (1, 4, 4, 2), np.dtype(np.int8), Q)
    g = Graph([x, a, y], [Operator(0, "PRELU", 1, (0, 1), (2,))], inputs=(0, 1), outputs=(2,))
    assert Executor(g).lut_ops == []


def test_real_prelu_kernel_tables_match_the_kernel():
    """The kernels' PRELU, tabled vs direct, on every int8 value and several alphas."""
    channels = 4
    a = Tensor(1, "alpha", (1, 1, channels), np.dtype(np.int8),
               Quantization(np.array([0.2 / 127], np.float32), np.array([0], np.int64)),
               np.array([[[127, -50, 3, 0]]], np.int8))  # fmt: skip
    x = Tensor(0, "x", (1, 16, 16, channels), np.dtype(np.int8),
               Quantization(np.array([0.031], np.float32), np.array([-7], np.int64)))  # fmt: skip
    y = Tensor(2, "y", (1, 16, 16, channels), np.dtype(np.int8),
               Quantization(np.array([0.017], np.float32), np.array([-90], np.int64)))  # fmt: skip
    g = Graph([x, a, y], [Operator(0, "PRELU", 1, (0, 1), (2,))], inputs=(0,), outputs=(2,))
    fast, slow = Executor(g), Executor(g, lookup_tables=False)
    assert fast.lut_ops == [0]
    values = np.arange(-128, 128, dtype=np.int8).reshape(1, 16, 16, 1).repeat(channels, axis=3)
    np.testing.assert_array_equal(fast.run([values])["y"], slow.run([values])["y"])


@pytest.mark.parametrize("beta", [1.0, 0.37])
def test_two_class_softmax_table_matches_the_kernel_on_every_pair(beta):
    x = Tensor(0, "x", (1, 256, 256, 2), np.dtype(np.int8),
               Quantization(np.array([0.11], np.float32), np.array([4], np.int64)))  # fmt: skip
    y = Tensor(1, "y", (1, 256, 256, 2), np.dtype(np.int8),
               Quantization(np.array([1 / 256], np.float32), np.array([-128], np.int64)))  # fmt: skip
    g = Graph([x, y], [Operator(0, "SOFTMAX", 1, (0,), (1,), {"beta": beta})], inputs=(0,), outputs=(1,))
    fast, slow = Executor(g), Executor(g, lookup_tables=False)
    assert fast.lut_ops == [0] and slow.lut_ops == []
    v = np.arange(-128, 128, dtype=np.int8)
    pairs = np.stack(np.meshgrid(v, v[::-1], indexing="ij"), axis=-1)[None]  # every (x0, x1) once
    np.testing.assert_array_equal(fast.run([pairs])["y"], slow.run([pairs])["y"])


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 70), st.sampled_from([(1, 3, 5), (1, 2, 3, 4), (3, 7)]), st.integers(0, 2**32 - 1))
def test_opencv_and_numpy_lookups_agree(channels, lead, seed):
    from payload.model.kernels.activations import lookup_per_channel
    from payload.model.lut import _cv2_lookup

    rng = np.random.default_rng(seed)
    table = rng.integers(-128, 128, (channels, 256)).astype(np.int8)
    shape = (*lead, channels)
    x = rng.integers(-128, 128, shape).astype(np.int8)
    expected = table[np.arange(channels), x.view(np.uint8)]  # table[c, byte] per element
    np.testing.assert_array_equal(lookup_per_channel(x, table), expected)
    np.testing.assert_array_equal(_cv2_lookup(table, shape)([x])[0], expected)
    one = table[:1]  # one table for every channel
    np.testing.assert_array_equal(_cv2_lookup(one, shape)([x])[0], one[0][x.view(np.uint8)])
