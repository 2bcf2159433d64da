"""Helpers shared by the `payload` commands: model and config options, the model path, progress, output files.

Importing this module is cheap (no numpy, no OpenCV): `payload config` runs without either.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from payload import paths
from payload.config import Config, load_config, parse_override
from payload.errors import InputError, ModelError, not_a_model_file
from payload.model import BACKEND_KINDS

if TYPE_CHECKING:
    from payload.model.backend import Backend
    from payload.model.metadata import ModelMetadata


def add_model_options(p: argparse.ArgumentParser) -> None:
    """--model/--backend/--threads and the generic --config/--set (replay, validate)."""
    p.add_argument(
        "--model", metavar="TFLITE", help="model file (default: the bundled models/landing_unet.tflite)"
    )
    p.add_argument(
        "--backend", choices=BACKEND_KINDS, help="inference backend (default: config model.backend, auto)"
    )
    p.add_argument(
        "--threads", type=int, metavar="N", help="CPU threads for litert (default: config model.threads)"
    )
    p.add_argument("--config", metavar="TOML", help="configuration file (see `payload config --default`)")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="override one configuration key (repeatable), e.g. --set perception.e1_kernel=11",
    )


def add_perception_options(p: argparse.ArgumentParser) -> None:
    """Thresholds, E1/E2 switches and the central square."""
    p.add_argument(
        "--theta-safe", type=float, metavar="θs", help="safety threshold (default: model metadata)"
    )
    p.add_argument("--theta-danger", type=float, metavar="θd", help="danger threshold (default: 1 - θs)")
    p.add_argument("--no-e1", action="store_true", help="disable the E1 box blur")
    p.add_argument("--no-e2", action="store_true", help="disable the E2 temporal history")
    p.add_argument(
        "--square",
        type=float,
        metavar="SIDE",
        help="central square side: fraction of the shorter side if <= 1, else source pixels",
    )


# Dedicated flags -> the config key they set (an attribute a command lacks is skipped).
FLAG_KEYS = {
    "model": "model.path",
    "backend": "model.backend",
    "threads": "model.threads",
    "theta_safe": "perception.theta_safe",
    "theta_danger": "perception.theta_danger",
    "square": "perception.square",
    "source": "camera.source",
    "mavlink": "mavlink.connection",
    "status_file": "service.status_file",
}
# Store-true switches -> (config key, value they set).
SWITCH_KEYS = {
    "no_e1": ("perception.e1", False),
    "no_e2": ("perception.e2", False),
    "loop": ("camera.loop", True),
}


def config_from_args(args: argparse.Namespace) -> Config:
    """Defaults < --config file < --set overrides < dedicated flags; ConfigError names the bad key."""
    overrides: list[tuple[str, Any]] = [parse_override(s) for s in getattr(args, "set", None) or []]
    for attr, key in FLAG_KEYS.items():
        value = getattr(args, attr, None)
        if value is not None:
            overrides.append((key, value))
    for attr, (key, value) in SWITCH_KEYS.items():
        if getattr(args, attr, False):
            overrides.append((key, value))
    return load_config(getattr(args, "config", None), overrides)


def model_path(cfg: Config) -> Path:
    """The configured model file, or the bundled default; ModelError if it is not a file."""
    if cfg.model.path:
        path = Path(cfg.model.path)
        if not path.is_file():
            raise not_a_model_file(path)
        return path
    path = paths.default_model()
    if not path.is_file():
        raise ModelError(
            f"the bundled model {path} is missing; pass --model MODEL.tflite "
            f"or set {paths.MODELS_ENV} to a folder holding {paths.DEFAULT_MODEL_NAME}"
        )
    return path


def open_model(cfg: Config) -> tuple[Backend, ModelMetadata, Path]:
    """(backend, metadata, path) of the configured model."""
    from payload.model.backends import open_backend
    from payload.model.metadata import load_metadata

    path = model_path(cfg)
    try:
        backend = open_backend(  # probe: a native runtime that crashes is an error line, not a core dump
            path, cfg.model.backend, cfg.model.threads, cfg.model.edgetpu_device, probe=True
        )
    except ModelError as exc:
        if str(path.name) in str(exc):
            raise
        raise ModelError(f"model {path}: {exc}") from None
    try:
        meta = load_metadata(path)
    except ModelError:
        backend.close()
        raise
    return backend, meta, path


class Progress:
    """A one-line progress bar with frames/s on stderr, only when stderr is a terminal."""

    def __init__(self, total: int, label: str = "", enabled: bool | None = None) -> None:
        self.total = total
        self.label = label
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self._t0 = time.perf_counter()
        self._last = 0.0
        self.done = 0

    def update(self, done: int) -> None:
        """Show `done` frames (at most every 0.1 s)."""
        self.done = done
        now = time.perf_counter()
        if not self.enabled or now - self._last < 0.1:
            return
        self._last = now
        fps = done / (now - self._t0) if now > self._t0 else 0.0
        if self.total > 0:
            frac = min(1.0, done / self.total)
            bar = "#" * int(30 * frac) + "-" * (30 - int(30 * frac))
            text = f"\r{self.label}[{bar}] {done}/{self.total} frames {fps:5.1f} frames/s"
        else:
            text = f"\r{self.label}{done} frames {fps:5.1f} frames/s"
        sys.stderr.write(text)
        sys.stderr.flush()

    def close(self) -> None:
        """Draw the final state and end the line."""
        if self.enabled:
            self._last = 0.0
            self.update(self.done)
            sys.stderr.write("\n")
            sys.stderr.flush()


def check_writable(path: Path, flag: str) -> None:
    """Fail before a long run, not after it, when `path` cannot be written (nothing is left behind)."""
    if path.is_dir():
        raise InputError(f"{flag} {path}: is a folder; give a file name")
    if not path.parent.is_dir():
        raise InputError(f"{flag} {path}: folder {path.parent} does not exist")
    existed = path.exists()
    try:
        with path.open("a"):
            pass
    except OSError as exc:
        raise InputError(f"{flag} {path}: cannot write there ({exc.strerror or exc})") from None
    if not existed:
        path.unlink(missing_ok=True)


def write_json(path: Path, data: Any) -> None:
    """`data` as indented JSON; InputError naming the path if it cannot be written."""
    try:
        path.write_text(json.dumps(data, indent=1) + "\n")
    except OSError as exc:
        raise InputError(f"cannot write {path}: {exc.strerror or exc}") from None
