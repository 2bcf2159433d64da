"""Where the bundled model and sample live (repository checkout or installed package)."""

from __future__ import annotations

import os
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
DATA_DIR = PACKAGE_DIR / "data"


def models_dir() -> Path:
    """The shipped models folder: $PAYLOAD_MODELS, else `models/` beside the package."""
    env = os.environ.get("PAYLOAD_MODELS")
    if env:
        return Path(env)
    return PACKAGE_DIR.parent / "models"


def default_model() -> Path:
    """The default CPU model; the backend picks `*_edgetpu.tflite` beside it when present."""
    return models_dir() / "landing_unet.tflite"


def sample_video() -> Path:
    """The bundled sample flight used by `payload replay` with no arguments."""
    return DATA_DIR / "sample.mp4"
