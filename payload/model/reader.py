"""Read a .tflite flatbuffer into a `Graph`, defensively: hostile bytes give `ModelError`, never a crash.

Parsing uses the `tflite` package (flatc-generated readers, a core dependency). Every vector length
is checked against the file size before it is iterated, every buffer against the file bounds, and
any exception the flatbuffers readers raise on garbage is converted to `ModelError`.

`load_model` = `parse_model` (structure) + `payload.model.checks.validate_graph` (can the emulator run it).
"""

from __future__ import annotations

import importlib
import re
from pathlib import Path
from typing import Any

import numpy as np
import tflite
from tflite.ActivationFunctionType import ActivationFunctionType
from tflite.BuiltinOperator import BuiltinOperator
from tflite.BuiltinOptions import BuiltinOptions
from tflite.Padding import Padding
from tflite.TensorType import TensorType

from payload.errors import ModelError
from payload.model.checks import validate_graph
from payload.model.graph import Graph, Operator, Quantization, Tensor

FILE_IDENTIFIER = b"TFL3"
MAX_FILE_BYTES = 2**31 - 1  # flatbuffers' uoffset limit; larger files are not valid single flatbuffers
MAX_ELEMENTS = 2**31 - 1  # per tensor, as TFLite's int32 dims allow

# TensorType enum value -> numpy dtype (only types a model we can describe may contain).
TENSOR_TYPES: dict[int, np.dtype] = {
    0: np.dtype("<f4"),
    1: np.dtype("<f2"),
    2: np.dtype("<i4"),
    3: np.dtype("u1"),
    4: np.dtype("<i8"),
    6: np.dtype("?"),
    7: np.dtype("<i2"),
    9: np.dtype("i1"),
    10: np.dtype("<f8"),
    12: np.dtype("<u8"),
    15: np.dtype("<u4"),
    16: np.dtype("<u2"),
}
TENSOR_TYPE_NAMES = {
    v: k for k, v in vars(TensorType).items() if not k.startswith("_") and isinstance(v, int)
}


def _enum_names(cls: type) -> dict[int, str]:
    return {v: k for k, v in vars(cls).items() if not k.startswith("_") and isinstance(v, int)}


OPCODE_NAMES = _enum_names(BuiltinOperator)
_OPTIONS_NAMES = _enum_names(BuiltinOptions)
_ENUM_FIELDS = {
    "fused_activation_function": _enum_names(ActivationFunctionType),
    "padding": _enum_names(Padding),
    "weights_format": {0: "DEFAULT", 1: "SHUFFLED4x16INT8"},
    "quantized_bias_type": TENSOR_TYPE_NAMES,
    "mode": {0: "REFLECT", 1: "SYMMETRIC"},
}
_SKIP_METHODS = re.compile(r"^(Init|GetRootAs.*|.*BufferHasIdentifier|.*IsNone|.*Length|.*AsNumpy)$")


def load_model(source: str | Path | bytes | bytearray | memoryview, *, validate: bool = True) -> Graph:
    """Load a .tflite model from a path or its bytes; `validate=False` skips the emulator's op checks."""
    buf = _read_source(source)
    try:
        graph = parse_model(buf)
        if validate:
            validate_graph(graph)
    except ModelError as exc:
        if isinstance(source, str | Path):  # name the file: "model file is empty" alone says not which
            raise ModelError(f"model {source}: {exc}") from None
        raise
    return graph


def _read_source(source: str | Path | bytes | bytearray | memoryview) -> bytes:
    if isinstance(source, bytes | bytearray | memoryview):
        return bytes(source)
    path = Path(source)
    try:
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise ModelError(f"model file {path} is {size} bytes, larger than a flatbuffer can be")
        return path.read_bytes()
    except OSError as exc:
        raise ModelError(f"cannot read model file {path}: {exc.strerror or exc}") from None


class _Reader:
    """Holds the buffer so that every length can be bounds-checked against it."""

    def __init__(self, buf: bytes) -> None:
        self.buf = buf
        self.size = len(buf)

    def count(self, n: int, elem_bytes: int, what: str) -> int:
        if n < 0 or n * elem_bytes > self.size:
            raise ModelError(f"corrupt model file: {what} declares {n} entries, more than the file holds")
        return n


def parse_model(buf: bytes) -> Graph:
    """Parse the flatbuffer structure of a TFLite model (first and only subgraph) into a Graph."""
    if len(buf) == 0:
        raise ModelError("model file is empty")
    if len(buf) < 8:
        raise ModelError(f"model file is truncated ({len(buf)} bytes)")
    if len(buf) > MAX_FILE_BYTES:
        raise ModelError(f"model is {len(buf)} bytes, larger than a flatbuffer can be")
    ident = bytes(buf[4:8])
    if ident != FILE_IDENTIFIER:
        raise ModelError(f"not a TFLite model: file identifier is {ident!r}, expected b'TFL3'")
    root = int.from_bytes(buf[0:4], "little")
    if root + 4 > len(buf):
        raise ModelError("corrupt model file: root table offset points past the end of the file")
    try:
        return _parse(_Reader(buf))
    except ModelError:
        raise
    except Exception as exc:  # flatbuffers raises assorted errors (struct.error, IndexError, ...) on garbage
        raise ModelError(f"corrupt or truncated model file ({type(exc).__name__}: {exc})"[:300]) from None


def _parse(r: _Reader) -> Graph:
    model = tflite.Model.GetRootAsModel(r.buf, 0)
    n_sub = r.count(model.SubgraphsLength(), 4, "subgraph list")
    if n_sub == 0:
        raise ModelError("model has no subgraph")
    if n_sub > 1:
        raise ModelError(f"model has {n_sub} subgraphs; only single-subgraph models are supported")
    buffers = [model.Buffers(i) for i in range(r.count(model.BuffersLength(), 4, "buffer list"))]
    codes = _opcodes(r, model)
    sub = model.Subgraphs(0)
    tensors = [
        _tensor(r, sub.Tensors(i), i, buffers) for i in range(r.count(sub.TensorsLength(), 4, "tensor list"))
    ]
    operators = [
        _operator(r, sub.Operators(i), i, codes) for i in range(r.count(sub.OperatorsLength(), 4, "op list"))
    ]
    metadata: dict[str, bytes] = {}
    for i in range(r.count(model.MetadataLength(), 4, "metadata list")):
        md = model.Metadata(i)
        name = _text(md.Name())
        b = md.Buffer()
        if 0 <= b < len(buffers):
            metadata[name] = _buffer_bytes(r, buffers[b], f"metadata {name!r}")
    return Graph(
        tensors=tensors,
        operators=operators,
        inputs=_int_list(r, sub, "Inputs", "subgraph inputs"),
        outputs=_int_list(r, sub, "Outputs", "subgraph outputs"),
        description=_text(model.Description()),
        metadata=metadata,
        schema_version=int(model.Version()),
    )


def _text(b: bytes | None) -> str:
    return b.decode("utf-8", errors="replace") if b else ""


def _int_list(r: _Reader, table: Any, field: str, what: str) -> tuple[int, ...]:
    n = r.count(getattr(table, field + "Length")(), 4, what)
    if n == 0:
        return ()
    return tuple(int(v) for v in getattr(table, field + "AsNumpy")())


def _opcodes(r: _Reader, model: Any) -> list[tuple[str, int, str]]:
    out = []
    for i in range(r.count(model.OperatorCodesLength(), 4, "operator code list")):
        oc = model.OperatorCodes(i)
        code = max(int(oc.BuiltinCode()), int(oc.DeprecatedBuiltinCode()))
        name = OPCODE_NAMES.get(code)
        if name is None:
            raise ModelError(f"operator code {i} has unknown builtin code {code}")
        out.append((name, int(oc.Version()), _text(oc.CustomCode())))
    return out


def _buffer_bytes(r: _Reader, b: Any, what: str) -> bytes:
    offset, size = int(b.Offset()), int(b.Size())
    if offset > 1:
        if size < 0 or offset + size > r.size:
            raise ModelError(f"corrupt model file: {what} data [{offset}, +{size}) lies outside the file")
        return r.buf[offset : offset + size]
    n = r.count(b.DataLength(), 1, f"{what} data")
    if n == 0:
        return b""
    return b.DataAsNumpy().tobytes()


def _tensor(r: _Reader, t: Any, index: int, buffers: list[Any]) -> Tensor:
    name = _text(t.Name()) or f"tensor_{index}"
    ttype = int(t.Type())
    dtype = TENSOR_TYPES.get(ttype)
    if dtype is None:
        tname = TENSOR_TYPE_NAMES.get(ttype, str(ttype))
        raise ModelError(f"tensor {name!r} (index {index}) has unsupported type {tname}")
    shape = _int_list(r, t, "Shape", f"tensor {name!r} shape")
    sig = _int_list(r, t, "ShapeSignature", f"tensor {name!r} shape_signature") or None
    if len(shape) > 8 or any(d < 0 for d in shape):
        raise ModelError(f"tensor {name!r} (index {index}) has an invalid or dynamic shape {list(shape)}")
    n_elems = 1
    for d in shape:
        n_elems *= d
    if n_elems > MAX_ELEMENTS:
        raise ModelError(f"tensor {name!r} (index {index}) declares {n_elems} elements, too large")
    quant = _quantization(r, t.Quantization(), name)
    data = None
    b = int(t.Buffer())
    if b < 0 or b >= max(len(buffers), 1):
        raise ModelError(f"tensor {name!r} (index {index}) refers to buffer {b}, which does not exist")
    if b > 0:
        raw = _buffer_bytes(r, buffers[b], f"tensor {name!r} buffer")
        if raw:
            if len(raw) != n_elems * dtype.itemsize:
                raise ModelError(
                    f"tensor {name!r} (index {index}): buffer holds {len(raw)} bytes, "
                    f"shape {list(shape)} of {dtype} needs {n_elems * dtype.itemsize}"
                )
            data = np.frombuffer(raw, dtype=dtype).reshape(shape).astype(dtype.newbyteorder("="))
            data.setflags(write=False)
    return Tensor(
        index=index,
        name=name,
        shape=tuple(shape),
        dtype=dtype.newbyteorder("="),
        quant=quant,
        data=data,
        shape_signature=tuple(sig) if sig is not None else None,
    )


def _quantization(r: _Reader, q: Any, name: str) -> Quantization | None:
    if q is None:
        return None
    n_s = r.count(q.ScaleLength(), 4, f"tensor {name!r} scales")
    n_z = r.count(q.ZeroPointLength(), 8, f"tensor {name!r} zero points")
    if n_s == 0:
        return None
    scale = np.array(q.ScaleAsNumpy(), dtype=np.float32)
    zp = np.array(q.ZeroPointAsNumpy(), dtype=np.int64) if n_z else np.zeros(n_s, np.int64)
    if zp.size != scale.size:
        if zp.size == 1:
            zp = np.full(scale.size, zp[0], dtype=np.int64)
        else:
            raise ModelError(f"tensor {name!r}: {scale.size} scales but {zp.size} zero points")
    return Quantization(scale=scale, zero_point=zp, axis=int(q.QuantizedDimension()))


def _operator(r: _Reader, op: Any, index: int, codes: list[tuple[str, int, str]]) -> Operator:
    ci = int(op.OpcodeIndex())
    if ci < 0 or ci >= len(codes):
        raise ModelError(f"op {index}: opcode index {ci} is out of range ({len(codes)} operator codes)")
    name, version, custom = codes[ci]
    options = _options(op, index, name)
    if custom:
        options["custom_code"] = custom
    return Operator(
        index=index,
        opcode=name,
        version=version,
        inputs=_int_list(r, op, "Inputs", f"op {index} {name} inputs"),
        outputs=_int_list(r, op, "Outputs", f"op {index} {name} outputs"),
        options=options,
    )


def _snake(name: str) -> str:
    return re.sub(r"(?<!^)(?=[A-Z])", "_", name).lower()


def _options(op: Any, index: int, opname: str) -> dict[str, Any]:
    """Builtin options as a dict: snake_case keys, enums as schema names, vectors as lists."""
    kind = int(op.BuiltinOptionsType())
    if kind == 0:
        return {}
    cls_name = _OPTIONS_NAMES.get(kind)
    if cls_name is None:
        raise ModelError(f"op {index} {opname}: unknown builtin options type {kind}")
    table = op.BuiltinOptions()
    if table is None:
        return {}
    cls = getattr(importlib.import_module(f"tflite.{cls_name}"), cls_name)
    obj = cls()
    obj.Init(table.Bytes, table.Pos)
    out: dict[str, Any] = {}
    for meth in _option_fields(cls):
        key = _snake(meth)
        fn = getattr(obj, meth)
        if fn.__code__.co_argcount == 2:
            n = getattr(obj, meth + "Length")()
            if n < 0 or n * 4 > len(table.Bytes):
                raise ModelError(f"op {index} {opname}: option {key} declares {n} entries")
            out[key] = [fn(j) for j in range(n)]
            continue
        value = fn()
        if key in _ENUM_FIELDS:
            value = _ENUM_FIELDS[key].get(int(value), f"UNKNOWN_{int(value)}")
        elif isinstance(value, bytes):
            value = _text(value)
        out[key] = value
    return out


_FIELDS_CACHE: dict[type, list[str]] = {}


def _option_fields(cls: type) -> list[str]:
    if cls not in _FIELDS_CACHE:
        _FIELDS_CACHE[cls] = [
            m
            for m, f in vars(cls).items()
            if callable(f) and not m.startswith("_") and not _SKIP_METHODS.match(m)
        ]
    return _FIELDS_CACHE[cls]
