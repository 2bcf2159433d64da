"""Build small .tflite models in memory without TensorFlow, for golden tests against LiteRT BUILTIN_REF.

Uses the flatbuffers object API of `ai_edge_litert.schema_py_generated`. A model is described by
`TensorSpec`s and `OpSpec`s; tensors with `data` become constants, the rest become graph inputs
(if no op produces them) or intermediates.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import flatbuffers
import numpy as np
from ai_edge_litert import schema_py_generated as schema

_TYPES = {"float32": 0, "int32": 2, "uint8": 3, "int64": 4, "int16": 7, "int8": 9}
_OPTIONS = {
    "CONV_2D": "Conv2DOptions",
    "DEPTHWISE_CONV_2D": "DepthwiseConv2DOptions",
    "TRANSPOSE_CONV": "TransposeConvOptions",
    "FULLY_CONNECTED": "FullyConnectedOptions",
    "MAX_POOL_2D": "Pool2DOptions",
    "AVERAGE_POOL_2D": "Pool2DOptions",
    "CONCATENATION": "ConcatenationOptions",
    "ADD": "AddOptions",
    "MUL": "MulOptions",
    "SOFTMAX": "SoftmaxOptions",
    "LEAKY_RELU": "LeakyReluOptions",
    "RESHAPE": "ReshapeOptions",
    "PAD": "PadOptions",
    "RESIZE_BILINEAR": "ResizeBilinearOptions",
    "RESIZE_NEAREST_NEIGHBOR": "ResizeNearestNeighborOptions",
    "QUANTIZE": "QuantizeOptions",
    "DEQUANTIZE": "DequantizeOptions",
    "TILE": "TileOptions",
    "SQUARED_DIFFERENCE": "SquaredDifferenceOptions",
}
_ENUMS = {
    "padding": schema.Padding,
    "fused_activation_function": schema.ActivationFunctionType,
}


@dataclass
class TensorSpec:
    """A tensor: dtype name, shape, optional quantization (scalars or per-channel lists) and data."""

    name: str
    shape: tuple[int, ...]
    dtype: str = "int8"
    scale: float | list[float] | None = None
    zero_point: int | list[int] | None = None
    axis: int = 0
    data: np.ndarray | None = None
    shape_signature: tuple[int, ...] | None = None


@dataclass
class OpSpec:
    """An operator: name, tensor names (None for an absent optional input), options, version."""

    opcode: str
    inputs: list[str | None]
    outputs: list[str]
    options: dict[str, Any] = field(default_factory=dict)
    version: int = 1
    deprecated_code: int | None = None  # override deprecated_builtin_code (e.g. 127)
    builtin_code: int | None = None  # override builtin_code (0 mimics pre-2.4 files)


def _camel(key: str) -> str:
    head, *rest = key.split("_")
    return head + "".join(p[:1].upper() + p[1:] for p in rest)


def _options(opcode: str, options: dict[str, Any]) -> tuple[int, Any]:
    cls_name = _OPTIONS.get(opcode)
    if cls_name is None:
        if options:
            raise ValueError(f"no options table known for {opcode}")
        return 0, None
    obj = getattr(schema, cls_name + "T")()
    for key, value in options.items():
        if key in _ENUMS and isinstance(value, str):
            value = getattr(_ENUMS[key], value)
        attr = _camel(key)
        if not hasattr(obj, attr):
            raise ValueError(f"{cls_name} has no field {key}")
        setattr(obj, attr, value)
    return getattr(schema.BuiltinOptions, cls_name), obj


def build_model(
    tensors: list[TensorSpec],
    ops: list[OpSpec],
    inputs: list[str] | None = None,
    outputs: list[str] | None = None,
) -> bytes:
    """Serialize the model. Default inputs: non-constant tensors no op writes; outputs: the last op's."""
    index = {t.name: i for i, t in enumerate(tensors)}
    produced = {o for op in ops for o in op.outputs}
    if inputs is None:
        inputs = [t.name for t in tensors if t.data is None and t.name not in produced]
    if outputs is None:
        outputs = list(ops[-1].outputs)

    model = schema.ModelT()
    model.version = 3
    model.description = "payload test model"
    model.buffers = [schema.BufferT()]
    sub = schema.SubGraphT()
    sub.tensors = []
    for t in tensors:
        tt = schema.TensorT()
        tt.name = t.name
        tt.shape = list(t.shape)
        tt.type = _TYPES[t.dtype]
        if t.shape_signature is not None:
            tt.shapeSignature = list(t.shape_signature)
        if t.scale is not None:
            q = schema.QuantizationParametersT()
            q.scale = [float(s) for s in np.atleast_1d(t.scale)]
            zp = t.zero_point if t.zero_point is not None else 0
            q.zeroPoint = [int(z) for z in np.atleast_1d(zp)]
            if len(q.zeroPoint) == 1 and len(q.scale) > 1:
                q.zeroPoint = q.zeroPoint * len(q.scale)
            q.quantizedDimension = t.axis
            tt.quantization = q
        if t.data is not None:
            b = schema.BufferT()
            np_type = {"int32": "<i4", "int64": "<i8", "float32": "<f4", "int16": "<i2"}.get(t.dtype, t.dtype)
            b.data = np.ascontiguousarray(np.asarray(t.data).astype(np_type)).view(np.uint8).ravel().tolist()
            tt.buffer = len(model.buffers)
            model.buffers.append(b)
        sub.tensors.append(tt)

    codes: list[tuple[str, int, int | None, int | None]] = []
    sub.operators = []
    for op in ops:
        key = (op.opcode, op.version, op.deprecated_code, op.builtin_code)
        if key not in codes:
            codes.append(key)
        o = schema.OperatorT()
        o.opcodeIndex = codes.index(key)
        o.inputs = [index[n] if n is not None else -1 for n in op.inputs]
        o.outputs = [index[n] for n in op.outputs]
        o.builtinOptionsType, o.builtinOptions = _options(op.opcode, op.options)
        sub.operators.append(o)
    sub.inputs = [index[n] for n in inputs]
    sub.outputs = [index[n] for n in outputs]
    model.subgraphs = [sub]
    model.operatorCodes = []
    for opcode, version, deprecated, builtin in codes:
        c = schema.OperatorCodeT()
        code = getattr(schema.BuiltinOperator, opcode)
        c.builtinCode = code if builtin is None else builtin
        c.deprecatedBuiltinCode = deprecated if deprecated is not None else min(code, 127)
        c.version = version
        model.operatorCodes.append(c)

    builder = flatbuffers.Builder(1024)
    builder.Finish(model.Pack(builder), file_identifier=b"TFL3")
    return bytes(builder.Output())


def single_op_model(
    opcode: str,
    inputs: list[TensorSpec | None],
    outputs: list[TensorSpec],
    options: dict[str, Any] | None = None,
    version: int = 1,
) -> bytes:
    """A model with one op; inputs without data become graph inputs, in order."""
    inputs = list(inputs)
    while inputs and inputs[-1] is None:  # trailing absent inputs are omitted, as the converter does
        inputs.pop()
    present = [t for t in inputs if t is not None]
    op = OpSpec(
        opcode, [t.name if t else None for t in inputs], [t.name for t in outputs], options or {}, version
    )
    return build_model(present + outputs, [op])


def run_reference(model: bytes, feeds: list[np.ndarray]) -> list[np.ndarray]:
    """Run the model with LiteRT's BUILTIN_REF kernels (the oracle) and return every output."""
    from ai_edge_litert.interpreter import Interpreter, OpResolverType

    interp = Interpreter(model_content=model, experimental_op_resolver_type=OpResolverType.BUILTIN_REF)
    interp.allocate_tensors()
    for detail, value in zip(interp.get_input_details(), feeds, strict=True):
        interp.set_tensor(detail["index"], value)
    interp.invoke()
    return [interp.get_tensor(d["index"]).copy() for d in interp.get_output_details()]


def run_emulator(model: bytes, feeds: list[np.ndarray]) -> list[np.ndarray]:
    """Run the model through payload's reader + ops.prepare, op by op (a minimal executor for tests)."""
    from payload.model.ops import prepare
    from payload.model.reader import load_model

    graph = load_model(model)
    values: dict[int, np.ndarray] = {i: v for i, v in zip(graph.inputs, feeds, strict=True)}
    for t in graph.tensors:
        if t.data is not None:
            values[t.index] = t.data
    for op in graph.operators:
        kernel = prepare(op, graph)
        outs = kernel([values[i] if i != -1 else None for i in op.inputs])
        for i, v in zip(op.outputs, outs, strict=True):
            values[i] = v
    return [values[i] for i in graph.outputs]


def assert_exact(model: bytes, feeds: list[np.ndarray]) -> list[np.ndarray]:
    """Run BUILTIN_REF and the emulator on the same bytes; require identical dtype, shape and values."""
    ref = run_reference(model, feeds)
    emu = run_emulator(model, feeds)
    assert len(ref) == len(emu)
    for r, e in zip(ref, emu, strict=True):
        assert e.dtype == r.dtype, (e.dtype, r.dtype)
        assert e.shape == r.shape, (e.shape, r.shape)
        bad = np.flatnonzero(r.ravel() != e.ravel())
        assert bad.size == 0, (
            f"{bad.size} of {r.size} differ, first at {bad[:5]}: "
            f"ref {r.ravel()[bad[:5]]} emu {e.ravel()[bad[:5]]}"
        )
    return ref


def random_q(rng: np.random.Generator, shape: tuple[int, ...], dtype: str) -> np.ndarray:
    """Uniform random 8-bit tensor."""
    lo, hi = (-128, 128) if dtype == "int8" else (0, 256)
    return rng.integers(lo, hi, shape).astype(dtype)
