"""Where the bundled model and sample live: an installed wheel, an editable install or a checkout.

One lookup for every kind of install:

1. `$PAYLOAD_MODELS`, when set: a folder holding `landing_unet.tflite` (and its `.json`,
   and `landing_unet_edgetpu.tflite` for the Coral) kept outside the package.
2. `payload/models/` inside the installed package: a wheel or sdist install, where the
   repository's top-level `models/` is shipped as package data (setup.py).
3. `models/` beside the package in a source checkout (also what an editable install sees):
   only where that folder is the payload checkout's own (pyproject.toml beside it), so an
   unrelated `site-packages/models/` is never taken for ours.

The sample flight is package data in every kind of install (`payload/data/`).
"""

from __future__ import annotations

import os
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
DATA_DIR = PACKAGE_DIR / "data"
MODELS_ENV = "PAYLOAD_MODELS"
DEFAULT_MODEL_NAME = "landing_unet.tflite"


def installed_models_dir() -> Path:
    """`models/` as installed from a wheel: `payload/models/`."""
    return PACKAGE_DIR / "models"


def checkout_models_dir() -> Path | None:
    """`models/` of the source checkout this package runs from, or None outside a checkout."""
    root = PACKAGE_DIR.parent
    if (root / "pyproject.toml").is_file() and (root / "models").is_dir():
        return root / "models"
    return None


def models_dir() -> Path:
    """The shipped models folder: $PAYLOAD_MODELS, else the installed package's, else the checkout's.

    Returns the installed location when none holds the default model, so that the error
    about a missing model names where a wheel install keeps it.
    """
    env = os.environ.get(MODELS_ENV)
    if env:
        return Path(env).expanduser()
    installed = installed_models_dir()
    if (installed / DEFAULT_MODEL_NAME).is_file():
        return installed
    checkout = checkout_models_dir()
    if checkout is not None and (checkout / DEFAULT_MODEL_NAME).is_file():
        return checkout
    return installed


def default_model() -> Path:
    """The default CPU model; the backend picks `*_edgetpu.tflite` beside it when present."""
    return models_dir() / DEFAULT_MODEL_NAME


def sample_video() -> Path:
    """The bundled sample flight used by `payload replay` with no arguments."""
    return DATA_DIR / "sample.mp4"
