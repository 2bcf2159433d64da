"""The inference backends behind `payload.model.backend.Backend`, and `open_backend` to pick one.

- `edgetpu`: LiteRT + the libedgetpu delegate on the compiled `*_edgetpu.tflite` beside the model.
- `litert`: LiteRT on the CPU (XNNPACK by default; `resolver="ref"` for the reference kernels).
- `numpy`: payload's own reader + executor (bit-exact with LiteRT's reference kernels).
- `auto`: the first of edgetpu, litert, numpy that opens; the reasons the others did not are logged
  and kept in `Backend.notes`. edgetpu and litert are native code: auto first opens each in a
  child process and runs one frame there (`payload.model.probe`), so a runtime that segfaults or
  aborts is reported and skipped like one that raises. `probe=True` does the same for one kind.

ai-edge-litert is optional: it is imported only when a LiteRT backend is opened.
"""

from __future__ import annotations

import ctypes
import dataclasses
import importlib
import importlib.util
import logging
import time
from pathlib import Path
from typing import Any

import numpy as np

from payload.errors import BackendUnavailable, InputError, ModelError, PayloadError, not_a_model_file
from payload.model import BACKEND_KINDS as KINDS
from payload.model.backend import Backend, InferenceResult, TensorSpec
from payload.model.graph import unique_names

log = logging.getLogger(__name__)

RESOLVERS = ("default", "ref", "builtin")  # default = optimized builtins + XNNPACK
EDGETPU_LIBRARY = "libedgetpu.so.1"
NUMPY_BLAS_THREADS = 1  # `threads` is for LiteRT; see NumpyBackend for why numpy's BLAS gets one
EDGETPU_CUSTOM_OP = b"edgetpu-custom-op"

LITERT_MISSING = (
    "ai-edge-litert is not installed (pip install 'payload[litert]' or pip install ai-edge-litert)"
)


def probabilities(spec: TensorSpec, raw: np.ndarray) -> np.ndarray:
    """Dequantized float32 [H, W, C] of an output tensor: batch dim dropped, C = 1 added if absent."""
    p = spec.dequantize(raw) if np.issubdtype(raw.dtype, np.integer) else raw.astype(np.float32)
    while p.ndim > 3 and p.shape[0] == 1:
        p = p[0]
    if p.ndim == 2:
        p = p[:, :, None]
    return p


def _check_frame(spec: TensorSpec, frame: np.ndarray) -> np.ndarray:
    """The frame reshaped to the input's full shape (batch dim optional); InputError if it does not fit."""
    frame = np.asarray(frame)
    if frame.dtype != spec.dtype:
        raise InputError(
            f"model input '{spec.name}' is {np.dtype(spec.dtype).name}, got a {frame.dtype.name} array"
        )
    if frame.shape == spec.shape:
        return frame
    if len(spec.shape) >= 1 and spec.shape[0] == 1 and frame.shape == spec.shape[1:]:
        return frame[None]
    raise InputError(
        f"model input '{spec.name}' wants shape {list(spec.shape)} (batch dim optional), "
        f"got {list(frame.shape)}"
    )


_BLAS_SET = ("scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads",
             "openblas_set_num_threads")  # fmt: skip
_BLAS_GET = ("scipy_openblas_get_num_threads64_", "scipy_openblas_get_num_threads",
             "openblas_get_num_threads")  # fmt: skip


def _loaded_openblas() -> list[str]:
    """Paths of the OpenBLAS libraries mapped into this process (Linux /proc; [] elsewhere)."""
    try:
        maps = Path("/proc/self/maps").read_text()
    except OSError:
        return []
    paths = {line.split()[-1] for line in maps.splitlines() if "openblas" in line.lower() and "/" in line}
    return sorted(paths)


def blas_threads(n: int | None = None) -> int | None:
    """Set (n given) and return numpy's OpenBLAS thread count; None when it is not OpenBLAS.

    Process-wide. Why: the conv kernels run on BLAS, and OpenBLAS threads spin-wait; on the
    2-core dev VM under load from other work, 2 BLAS threads ran the 3-stage U-Net 4.7x slower
    than 1 (1650 vs 352 ms per frame).
    """
    np.zeros((2, 2)) @ np.zeros((2, 2))  # make sure numpy's BLAS is loaded
    for path in _loaded_openblas():
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        setter = next((getattr(lib, f) for f in _BLAS_SET if hasattr(lib, f)), None)
        getter = next((getattr(lib, f) for f in _BLAS_GET if hasattr(lib, f)), None)
        if setter is None or getter is None:
            continue
        if n is not None:
            setter(ctypes.c_int(n))
        getter.restype = ctypes.c_int
        return int(getter())
    return None


class NumpyBackend(Backend):
    """payload's reader and executor: no dependency beyond numpy, bit-exact with BUILTIN_REF.

    threads: numpy's BLAS thread count (process-wide, see `blas_threads`); None leaves it alone.
    `open_backend` opens it with 1: with 2 OpenBLAS threads the paper U-Net ran 6x slower on
    the loaded 2-core dev VM (4.0 s vs 0.68 s per frame), and the pipeline shares the CPU.
    """

    name = "numpy"

    def __init__(
        self, model: str | Path | bytes, *, profile: bool = False, threads: int | None = None
    ) -> None:
        from payload.model.executor import Executor
        from payload.model.reader import load_model

        self.graph = load_model(model)
        if len(self.graph.inputs) != 1:
            raise ModelError(f"model has {len(self.graph.inputs)} inputs; the pipeline needs exactly one")
        self.executor = Executor(self.graph, profile=profile)
        self.input = _spec_of(self.graph.tensors[self.graph.inputs[0]])
        self.outputs = [
            dataclasses.replace(_spec_of(t), name=name)
            for t, name in zip(self.graph.output_tensors(), self.executor.output_names, strict=True)
        ]
        self.notes: list[str] = []
        blas = blas_threads(threads) if threads is not None else blas_threads()
        self.detail = "numpy emulator" + (f" ({blas} BLAS thread{'s' if blas != 1 else ''})" if blas else "")

    def infer(self, frame: np.ndarray) -> InferenceResult:
        """Run one frame through the numpy executor."""
        x = _check_frame(self.input, frame)
        t0 = time.perf_counter()
        raw = self.executor.run([x])
        ms = (time.perf_counter() - t0) * 1e3
        outputs = {spec.name: raw[spec.name] for spec in self.outputs}
        return InferenceResult(outputs, probabilities(self.outputs[0], outputs[self.outputs[0].name]), ms)


def _spec_of(tensor: Any) -> TensorSpec:
    scale, zp = tensor.quant.scalar if tensor.quant is not None else (0.0, 0)
    return TensorSpec(tensor.name, tuple(int(d) for d in tensor.shape), np.dtype(tensor.dtype), scale, zp)


def import_litert() -> Any:
    """The `ai_edge_litert.interpreter` module, or BackendUnavailable saying what to install."""
    try:
        return importlib.import_module("ai_edge_litert.interpreter")
    except ImportError:
        raise BackendUnavailable(LITERT_MISSING) from None


class LiteRTBackend(Backend):
    """A LiteRT interpreter: CPU (XNNPACK or the reference kernels) or with the Edge TPU delegate."""

    def __init__(
        self,
        model_path: str | Path,
        *,
        threads: int = 2,
        resolver: str = "default",
        delegate: Any = None,
        name: str = "litert",
    ) -> None:
        if resolver not in RESOLVERS:
            raise BackendUnavailable(f"unknown LiteRT resolver {resolver!r}; choose one of {RESOLVERS}")
        if threads < 1:
            raise BackendUnavailable(f"threads must be >= 1, got {threads}")
        lite = import_litert()
        path = Path(model_path)
        if not path.is_file():
            raise ModelError(f"model {path}: no such file")
        types = lite.OpResolverType
        resolver_type = {
            "default": types.AUTO,
            "ref": types.BUILTIN_REF,
            "builtin": types.BUILTIN_WITHOUT_DEFAULT_DELEGATES,
        }[resolver]
        try:
            self._interp = lite.Interpreter(
                model_path=str(path),
                num_threads=threads,
                experimental_op_resolver_type=resolver_type,
                experimental_delegates=[delegate] if delegate is not None else None,
            )
            self._interp.allocate_tensors()
        except (ValueError, RuntimeError) as exc:
            raise ModelError(f"model {path}: LiteRT cannot load it: {_one_line(exc)}") from None
        self.name = name
        self.detail = (
            f"{name} ({'edgetpu delegate' if delegate is not None else resolver_label(resolver)}, "
            f"{threads} thread{'s' if threads != 1 else ''})"
        )
        self.notes: list[str] = []
        self.model_path = path
        ins = self._interp.get_input_details()
        if len(ins) != 1:
            raise ModelError(f"model {path} has {len(ins)} inputs; the pipeline needs exactly one")
        self._in_index = ins[0]["index"]
        self.input = _spec_from_details(ins[0])
        outs = self._interp.get_output_details()
        self._out_index = [d["index"] for d in outs]
        names = unique_names((d["name"], d["index"]) for d in outs)
        self.outputs = [_spec_from_details(d, name) for d, name in zip(outs, names, strict=True)]

    def infer(self, frame: np.ndarray) -> InferenceResult:
        """Run one frame through the LiteRT interpreter."""
        if self._interp is None:
            raise BackendUnavailable(f"{self.name} backend is closed")
        x = _check_frame(self.input, frame)
        self._interp.set_tensor(self._in_index, np.ascontiguousarray(x))
        t0 = time.perf_counter()
        self._interp.invoke()
        ms = (time.perf_counter() - t0) * 1e3
        outputs = {
            spec.name: self._interp.get_tensor(i)
            for spec, i in zip(self.outputs, self._out_index, strict=True)
        }
        return InferenceResult(outputs, probabilities(self.outputs[0], outputs[self.outputs[0].name]), ms)

    def close(self) -> None:
        """Drop the interpreter (and with it the delegate and its device)."""
        self._interp = None


def resolver_label(resolver: str) -> str:
    """How reports name a LiteRT op resolver."""
    return {"default": "xnnpack", "ref": "BUILTIN_REF", "builtin": "builtin kernels"}[resolver]


def _spec_from_details(d: dict[str, Any], name: str | None = None) -> TensorSpec:
    scale, zp = d.get("quantization", (0.0, 0))
    return TensorSpec(name or d["name"], tuple(int(s) for s in d["shape"]), np.dtype(d["dtype"]), scale, zp)


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text[:300] or type(exc).__name__


def compiled_model_for(model_path: Path) -> Path:
    """The Edge TPU model for `model_path`: itself if compiled, else `<stem>_edgetpu.tflite` beside it."""
    if is_compiled_for_edgetpu(model_path):
        return model_path
    twin = model_path.with_name(model_path.stem + "_edgetpu.tflite")
    if twin.is_file():
        return twin
    raise BackendUnavailable(
        f"no Edge TPU model: {model_path.name} is not compiled and {twin.name} is not beside it "
        "(compile it with edgetpu_compiler)"
    )


def is_compiled_for_edgetpu(model_path: Path) -> bool:
    """True when the file holds the `edgetpu-custom-op` the Edge TPU compiler emits."""
    try:
        return EDGETPU_CUSTOM_OP in model_path.read_bytes()
    except OSError:
        return False


def check_libedgetpu() -> None:
    """BackendUnavailable when libedgetpu cannot be loaded (checked before load_delegate, which
    would also print a stray "Exception ignored" to stderr)."""
    try:
        ctypes.CDLL(EDGETPU_LIBRARY)
    except OSError:
        raise BackendUnavailable(
            f"{EDGETPU_LIBRARY} is not installed (install libedgetpu1-std from the Coral apt repository)"
        ) from None


def load_edgetpu_delegate(device: str = "") -> Any:
    """The libedgetpu external delegate for `device` ("" = first found, "usb:0", "pci:0", ...)."""
    lite = import_litert()
    options = {"device": device} if device else {}
    check_libedgetpu()
    try:
        return lite.load_delegate(EDGETPU_LIBRARY, options)
    except (ValueError, RuntimeError) as exc:  # library loaded, delegate not created: no device
        where = f" {device}" if device else ""
        raise BackendUnavailable(f"no Edge TPU{where} usable: {_one_line(exc)}") from None


def open_edgetpu(model_path: Path, *, threads: int = 2, device: str = "") -> LiteRTBackend:
    """LiteRT with the Edge TPU delegate on the compiled twin of `model_path`."""
    import_litert()  # the most basic missing piece is reported first
    compiled = compiled_model_for(model_path)
    delegate = load_edgetpu_delegate(device)
    backend = LiteRTBackend(compiled, threads=threads, delegate=delegate, name="edgetpu")
    backend.detail = f"edgetpu ({device or 'first device'}, {compiled.name})"
    return backend


def open_backend(
    model_path: str | Path,
    kind: str = "auto",
    threads: int = 2,
    device: str = "",
    *,
    resolver: str = "default",
    probe: bool = False,
) -> Backend:
    """Open `model_path` on backend `kind` (see module doc). Raises BackendUnavailable or ModelError.

    threads: LiteRT's CPU threads (the numpy backend always runs BLAS on one thread).
    probe: try edgetpu/litert in a child process first (auto always does), so that a crash in
    the native runtime is an error here, not the end of this process.
    """
    path = Path(model_path)
    if kind not in KINDS:
        raise BackendUnavailable(f"unknown backend {kind!r}; choose one of {', '.join(KINDS)}")
    if not path.is_file():
        raise not_a_model_file(path)
    if kind == "numpy":
        return NumpyBackend(path, threads=NUMPY_BLAS_THREADS)
    if kind == "auto":
        return _open_auto(path, threads=threads, device=device, resolver=resolver)
    if probe:
        probe_native(path, kind, threads=threads, device=device, resolver=resolver)
    if kind == "litert":
        return LiteRTBackend(path, threads=threads, resolver=resolver)
    return open_edgetpu(path, threads=threads, device=device)


def litert_installed() -> bool:
    """Whether ai-edge-litert can be imported, found without importing (running) any of it."""
    try:
        return importlib.util.find_spec("ai_edge_litert") is not None
    except ImportError:  # an import hook refuses it
        return False
    except ValueError:  # in sys.modules without a spec: something stands in for it
        return True


def probe_native(path: Path, kind: str, *, threads: int, device: str, resolver: str) -> None:
    """The cheap checks here (no native code runs), then one frame in a child (`payload.model.probe`)."""
    from payload.model import probe

    if resolver not in RESOLVERS:
        raise BackendUnavailable(f"unknown LiteRT resolver {resolver!r}; choose one of {RESOLVERS}")
    if not litert_installed():
        raise BackendUnavailable(LITERT_MISSING)
    if kind == "edgetpu":
        compiled_model_for(path)
        check_libedgetpu()
    probe.probe(path, kind, threads=threads, device=device, resolver=resolver)


def _open_auto(path: Path, *, threads: int, device: str, resolver: str) -> Backend:
    def probed(kind: str, opener: Any) -> Any:
        def attempt() -> Backend:
            probe_native(path, kind, threads=threads, device=device, resolver=resolver)
            return opener()

        return attempt

    attempts = (
        ("edgetpu", probed("edgetpu", lambda: open_edgetpu(path, threads=threads, device=device))),
        ("litert", probed("litert", lambda: LiteRTBackend(path, threads=threads, resolver=resolver))),
        ("numpy", lambda: NumpyBackend(path, threads=NUMPY_BLAS_THREADS)),
    )
    reasons: list[tuple[str, PayloadError]] = []
    for name, opener in attempts:
        try:
            backend = opener()
        except (BackendUnavailable, ModelError) as exc:
            log.info("backend %s not used: %s", name, exc)
            reasons.append((name, exc))
            continue
        notes = [f"{n} not used: {e}" for n, e in reasons]
        backend.notes = notes
        log.info("backend auto: running %s%s", backend.detail or name, "".join(f"; {n}" for n in notes))
        return backend
    summary = "; ".join(f"{n}: {e}" for n, e in reasons)
    if any(isinstance(e, ModelError) for _, e in reasons):
        raise ModelError(f"no backend can run {path.name}: {summary}")
    raise BackendUnavailable(f"no backend available for {path.name}: {summary}")
