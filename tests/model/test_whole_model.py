"""Whole fixture U-Nets: the numpy backend equals LiteRT BUILTIN_REF exactly, tensor for tensor.

XNNPACK: within 1 LSB per op; end to end the fixtures amplify that (see the test docstrings).
Fixture models (tests/fixtures/models, made by tools/model with the real TF converter): the paper
U-Net (512x512, 8/16/32/64, transpose-conv decoder, PReLU, 2-class softmax), a 3-stage variant, a
width variant and a 1-channel logistic head. Each model runs only a few times (numpy at 512x512
takes about a second).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from tflite_builder import OpSpec, build_model
from tflite_builder import TensorSpec as TS

from payload.model.backends import NumpyBackend, open_backend
from payload.model.executor import Executor
from payload.model.graph import Graph, Operator, Tensor
from payload.model.reader import load_model

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "models"
MODELS = ["unet_paper", "unet_3stage", "unet_wide", "unet_logistic"]


def inputs(shape: tuple[int, ...], seed: int) -> dict[str, np.ndarray]:
    """A uniform random frame and a structured one (gradient, disc, saturated stripes, noise)."""
    rng = np.random.default_rng(seed)
    h, w = shape[1], shape[2]
    yy, xx = np.mgrid[0:h, 0:w]
    disc = ((yy - h / 3) ** 2 + (xx - w / 2) ** 2 < (min(h, w) / 4) ** 2) * 90.0
    stripes = np.where((xx // 16) % 2 == 0, 255.0, 0.0) * (yy > 3 * h // 4)
    structured = np.clip(xx * 200.0 / w + disc + stripes + rng.normal(0, 8, (h, w)), 0, 255)
    return {
        "random": rng.integers(0, 256, shape, dtype=np.uint8),
        "structured": structured.astype(np.uint8).reshape(shape),
    }


@pytest.fixture(scope="module", params=MODELS)
def runs(request):
    """Outputs of numpy, BUILTIN_REF and XNNPACK on both inputs for one model (computed once)."""
    path = FIXTURES / f"{request.param}.tflite"
    numpy_b = open_backend(path, "numpy")
    ref_b = open_backend(path, "litert", resolver="ref", threads=1)
    xnn_b = open_backend(path, "litert", threads=2)
    results = {}
    for name, x in inputs(numpy_b.input.shape, seed=len(request.param)).items():
        results[name] = tuple(b.infer(x) for b in (numpy_b, ref_b, xnn_b))
    return request.param, numpy_b, results


def test_numpy_equals_builtin_ref_exactly(runs):
    model, _, results = runs
    for name, (ours, ref, _) in results.items():
        assert list(ours.outputs) == list(ref.outputs)
        for key in ours.outputs:
            a, b = ours.outputs[key], ref.outputs[key]
            assert a.dtype == b.dtype and a.shape == b.shape
            diff = a.astype(int) - b.astype(int)
            assert not diff.any(), (
                f"{model}/{name}/{key}: {np.count_nonzero(diff)} of {diff.size} differ, max {abs(diff).max()}"
            )
        np.testing.assert_array_equal(ours.probabilities, ref.probabilities)


def test_numpy_close_to_xnnpack_end_to_end(runs):
    """Whole-model numpy vs XNNPACK: a sanity bound, not the 2 LSB target.

    numpy equals BUILTIN_REF exactly (above), and BUILTIN_REF itself differs from XNNPACK by up to
    ~100 LSB on these fixtures: XNNPACK's fp32 requantization differs by 1 LSB on ~0.1 % of each
    conv's outputs (see test_each_op_within_1_lsb_of_xnnpack), and the untrained fixtures (logit
    std 2, PReLU gains > 1) amplify that through ~40 layers into a 2-class softmax. What must hold
    end to end is the site decision: the class verdicts agree on almost every pixel.
    """
    model, _, results = runs
    for name, (ours, _, xnn) in results.items():
        d = np.abs(ours.probabilities - xnn.probabilities) * 256
        agree = np.mean((ours.probabilities[..., -1] > 0.5) == (xnn.probabilities[..., -1] > 0.5))
        assert d.mean() < 12, f"{model}/{name}: mean {d.mean():.2f} LSB"
        assert agree > 0.95, f"{model}/{name}: verdicts agree on {agree:.2%}"


def _spec(t: Tensor) -> TS:
    q = t.quant
    return TS(
        t.name,
        tuple(int(d) for d in t.shape),
        np.dtype(t.dtype).name,
        None if q is None else [float(s) for s in q.scale],
        None if q is None else [int(z) for z in q.zero_point],
        0 if q is None else q.axis,
        t.data,
    )


def single_op(graph: Graph, op: Operator) -> bytes:
    """`op` of `graph` alone in a model (same constants, quantization and options)."""
    names = [graph.tensors[i].name if i != -1 else None for i in op.inputs]
    tensors = [graph.tensors[i] for i in (*op.inputs, *op.outputs) if i != -1]
    enums = ("padding", "fused_activation_function")  # the string-valued options the builder maps
    options = {k: v for k, v in op.options.items() if k in enums or not isinstance(v, str)}
    spec = OpSpec(op.opcode, names, [graph.tensors[i].name for i in op.outputs], options, op.version)
    return build_model([_spec(t) for t in tensors], [spec])


@pytest.mark.parametrize("model", ["unet_3stage", "unet_logistic"])
def test_each_op_within_1_lsb_of_xnnpack(model):
    """Every op fed the same input as ours: LiteRT default (XNNPACK) within 1 LSB, on < 1 % of outputs."""
    from ai_edge_litert.interpreter import Interpreter

    graph = load_model(FIXTURES / f"{model}.tflite")
    ex = Executor(graph, preserve_all=True)
    ex.run([inputs(graph.tensors[graph.inputs[0]].shape, seed=11)["structured"]])
    for op in graph.operators:
        interp = Interpreter(model_content=single_op(graph, op), num_threads=2)
        interp.allocate_tensors()
        feeds = [ex.tensor(i) for i in op.inputs if i != -1 and not graph.tensors[i].is_constant]
        for detail, value in zip(interp.get_input_details(), feeds, strict=True):
            interp.set_tensor(detail["index"], value)
        interp.invoke()
        theirs = interp.get_tensor(interp.get_output_details()[0]["index"]).astype(int)
        d = np.abs(theirs - ex.tensor(op.outputs[0]).astype(int))
        assert d.max() <= 1, f"op {op.index} {op.opcode}: max {d.max()} LSB"
        assert np.mean(d > 0) < 0.01, f"op {op.index} {op.opcode}: {np.mean(d > 0):.3%} differ"


def test_outputs_are_not_degenerate(runs):
    """Guards the comparisons above against a model whose output is constant."""
    _, _, results = runs
    for ours, _, _ in results.values():
        for value in ours.outputs.values():
            assert np.unique(value).size > 8


def test_every_intermediate_equals_builtin_ref():
    """Per-op cross-check on the 3-stage model: each tensor the executor keeps, vs LiteRT's."""
    from ai_edge_litert.interpreter import Interpreter, OpResolverType

    path = FIXTURES / "unet_3stage.tflite"
    backend = NumpyBackend(path)
    ex = Executor(backend.graph, preserve_all=True)
    x = inputs(backend.input.shape, seed=3)["structured"]
    ex.run([x])
    interp = Interpreter(
        model_path=str(path),
        experimental_op_resolver_type=OpResolverType.BUILTIN_REF,
        experimental_preserve_all_tensors=True,
    )
    interp.allocate_tensors()
    interp.set_tensor(interp.get_input_details()[0]["index"], x)
    interp.invoke()
    compared = 0
    for op in backend.graph.operators:
        for i in op.outputs:
            ours, theirs = ex.tensor(i), interp.get_tensor(i)
            assert ours.shape == theirs.shape, f"op {op.index} {op.opcode}: shape"
            mismatch = np.count_nonzero(ours != theirs)
            assert mismatch == 0, f"op {op.index} {op.opcode}: {mismatch} of {ours.size} differ"
            compared += 1
    assert compared == len(backend.graph.operators)
