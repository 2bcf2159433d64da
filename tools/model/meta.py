"""Writing the ModelMetadata JSON beside a .tflite (the runtime reads it with load_metadata).

Pure Python: no TensorFlow import, so CI can test it.
"""

from __future__ import annotations

import json
import platform
import shlex
import sys
from dataclasses import asdict
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any

from payload.model.metadata import ModelMetadata, metadata_path
from tools.model.unet import UNetSpec

# Paper (shared/paper) defaults: V2 thresholds θs = 0.6, θd = 0.4; E1 box kernel 15; E2 history 5.
PAPER_THETA_SAFE = 0.6
PAPER_THETA_DANGER = 0.4
PAPER_E1_KERNEL = ModelMetadata.e1_kernel  # the runtime's fallback for metadata without them
PAPER_E2_HISTORY = ModelMetadata.e2_history

# The fix of the author's double /255: the network sees pixel / 255 in [0, 1].
INPUT_SCALE = 1.0 / 255.0
INPUT_OFFSET = 0.0

TOOL_PACKAGES = ("tensorflow-cpu", "tensorflow", "keras", "ai-edge-litert", "numpy")


def tool_versions() -> dict[str, str]:
    """Installed versions of the packages that shape a converted model (absent ones omitted)."""
    out = {"python": platform.python_version()}
    for name in TOOL_PACKAGES:
        try:
            out[name] = importlib_metadata.version(name)
        except importlib_metadata.PackageNotFoundError:
            continue
    return out


def command_line(prog: str, argv: list[str] | None = None) -> str:
    """`prog` plus the arguments it runs with, quoted so it can be pasted back into a shell."""
    args = sys.argv[1:] if argv is None else argv
    return " ".join([prog, *(shlex.quote(a) for a in args)])


def classes_for(spec: UNetSpec) -> tuple[str, ...]:
    """Output-channel class names: (danger, safe) for softmax, (safe,) = P(safe) for logistic."""
    return ("danger", "safe") if spec.head == "softmax" else ("safe",)


def metadata_for(
    spec: UNetSpec,
    name: str,
    *,
    theta_safe: float = PAPER_THETA_SAFE,
    theta_danger: float = PAPER_THETA_DANGER,
    e1_kernel: int = PAPER_E1_KERNEL,
    e2_history: int = PAPER_E2_HISTORY,
    extra: dict[str, Any] | None = None,
) -> ModelMetadata:
    """The metadata of a model built from `spec` and converted at spec.height x spec.width."""
    info: dict[str, Any] = {"architecture": asdict(spec), "tools": tool_versions()}
    info.update(extra or {})
    info = json.loads(json.dumps(info))  # JSON-native (lists, not tuples): equal to what is read back
    return ModelMetadata(
        name=name,
        input_height=spec.height,
        input_width=spec.width,
        channels=spec.channels,
        input_scale=INPUT_SCALE,
        input_offset=INPUT_OFFSET,
        classes=classes_for(spec),
        safe_class="safe",
        theta_safe=theta_safe,
        theta_danger=theta_danger,
        e1_kernel=e1_kernel,
        e2_history=e2_history,
        extra=info,
    )


def write_model(tflite_path: Path, flatbuffer: bytes, meta: ModelMetadata) -> Path:
    """Write the .tflite and its .json side by side; returns the JSON path."""
    tflite_path = Path(tflite_path)
    tflite_path.parent.mkdir(parents=True, exist_ok=True)
    tflite_path.write_bytes(flatbuffer)
    json_path = metadata_path(tflite_path)
    json_path.write_text(meta.to_json() + "\n")
    return json_path
