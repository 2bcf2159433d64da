"""Error types whose message is shown to the user as one line (the CLI exits 2 on them)."""

from __future__ import annotations

from pathlib import Path


class PayloadError(Exception):
    """Base of every error the CLI reports as a one-line message and exit code 2."""


class ModelError(PayloadError):
    """The model file is unreadable, corrupt, or uses something the runtime cannot run."""


class BackendUnavailable(PayloadError):
    """A backend cannot run here (missing package, missing libedgetpu, no device)."""


class InputError(PayloadError):
    """A user-supplied input (video, image, tensor, manifest, camera) is missing or unusable."""


class ConfigError(PayloadError):
    """A configuration key or value is unknown or invalid."""


def not_a_model_file(path: str | Path) -> ModelError:
    """The error for a model path that is not a file: missing, or a folder."""
    what = "is a folder, not a .tflite file" if Path(path).is_dir() else "no such file"
    return ModelError(f"model {path}: {what}")
