"""Model metadata: the JSON file written beside each .tflite by `tools.model convert`.

The runtime takes normalization, class order and default thresholds from here, never from
constants in code (the paper's training code scaled inputs by 1/255 twice; the metadata is
where the truth about a model's input lives).
"""

from __future__ import annotations

import json
import logging
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from payload.errors import ModelError

log = logging.getLogger(__name__)


CHANNELS = (1, 3)  # input channels a model may have: grey or RGB
# per-frame input normalizations (perception.preprocess), each with the power its exponent is raised to
NORMALIZE_STRENGTH = {"median-gamma": 1.0, "median-gamma-half": 0.5}
NORMALIZATIONS = ("none", *NORMALIZE_STRENGTH)


@dataclass(frozen=True)
class ModelMetadata:
    """What the pipeline needs to know about a model beyond its tensors.

    normalization: the float the network was trained on is `pixel * input_scale + input_offset`
    for an 8-bit pixel (0..255) of each input channel. channels: 1 (grey) or 3 (RGB, in that order).
    input_normalization: a per-frame brightness normalization applied to the model-size image
    before that mapping ("none", "median-gamma" or its half-strength form "median-gamma-half":
    `perception.preprocess.normalize_image`).
    classes: names in output-channel order; a 1-channel
    logistic head has one name, the class its output is the probability of.
    """

    name: str = "unknown"
    input_height: int = 512
    input_width: int = 512
    channels: int = 1
    input_scale: float = 1.0 / 255.0
    input_offset: float = 0.0
    classes: tuple[str, ...] = ("danger", "safe")
    safe_class: str = "safe"
    theta_safe: float = 0.5
    theta_danger: float = 0.5
    e1_kernel: int = 15
    e2_history: int = 5
    input_normalization: str = "none"
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def safe_index(self) -> int:
        """The output channel that holds P(safe)."""
        return self.classes.index(self.safe_class)

    def to_json(self) -> str:
        """The metadata as the JSON text of the model's sidecar file."""
        d = asdict(self)
        d["classes"] = list(self.classes)
        return json.dumps(d, indent=2, sort_keys=False)


def metadata_path(model_path: Path) -> Path:
    """`foo.json` for `foo.tflite` and for its compiled twin `foo_edgetpu.tflite`."""
    stem = model_path.stem.removesuffix("_edgetpu")
    return model_path.with_name(stem + ".json")


def load_metadata(model_path: str | Path) -> ModelMetadata:
    """Read the metadata beside `model_path`; defaults (with a warning) when there is none."""
    path = metadata_path(Path(model_path))
    if not path.exists():
        log.warning("no metadata %s: assuming defaults (input/255, classes danger,safe)", path.name)
        return ModelMetadata(name=Path(model_path).stem)
    try:
        raw = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ModelError(f"model metadata {path}: not readable JSON ({exc})") from None
    if not isinstance(raw, dict):
        raise ModelError(f"model metadata {path}: expected a JSON object")
    known = {f for f in ModelMetadata.__dataclass_fields__}
    kwargs = {k: v for k, v in raw.items() if k in known}
    extra = dict(raw.get("extra", {}))
    extra.update({k: v for k, v in raw.items() if k not in known})
    kwargs["extra"] = extra
    if "classes" in kwargs:
        kwargs["classes"] = tuple(kwargs["classes"])
    try:
        meta = ModelMetadata(**kwargs)
    except (TypeError, ValueError) as exc:
        raise ModelError(f"model metadata {path}: {exc}") from None
    if meta.channels not in CHANNELS:
        raise ModelError(
            f"model metadata {path}: channels {meta.channels!r} must be 1 (grey) or 3 (RGB); "
            "fix the JSON or re-export it with `python -m tools.model convert`"
        )
    if meta.input_normalization not in NORMALIZATIONS:
        raise ModelError(
            f"model metadata {path}: input_normalization {meta.input_normalization!r} must be one of "
            f"{', '.join(NORMALIZATIONS)}; fix the JSON or re-export it with `python -m tools.model convert`"
        )
    if meta.safe_class not in meta.classes:
        raise ModelError(
            f"model metadata {path}: safe_class {meta.safe_class!r} is not one of classes "
            f"{list(meta.classes)}; fix the JSON or re-export it with `python -m tools.model convert`"
        )
    return meta
