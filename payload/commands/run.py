"""`payload run`: the live service (camera -> isolated inference -> decision -> MAVLink LANDING_TARGET)."""

from __future__ import annotations

import argparse
import asyncio
import logging
import os
from pathlib import Path

from payload.commands.common import config_from_args, model_path
from payload.config import Config
from payload.errors import ConfigError, ModelError

log = logging.getLogger("payload.service")


DESCRIPTION = (
    "Run the onboard service. Works without a config file: defaults for everything, the bundled "
    "model, backend auto."
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The `payload run` options."""
    p.add_argument("--config", metavar="FILE", help="TOML configuration (see `payload config --default`)")
    p.add_argument(
        "--source",
        metavar="SRC",
        help="camera.source: /dev/video0, 0, rtsp://..., a GStreamer "
        "pipeline (with '!'), picamera2, stream:HOST:PORT (a local frame stream), or a video file",
    )
    p.add_argument("--loop", action="store_true", help="camera.loop: loop a video file")
    p.add_argument(
        "--mavlink",
        metavar="CONN",
        help="mavlink.connection: /dev/ttyAMA0:921600, udpout:HOST:PORT, udpin:HOST:PORT, tcp:HOST:PORT",
    )
    p.add_argument("--backend", metavar="B", help="model.backend: auto, edgetpu, litert or numpy")
    p.add_argument("--model", metavar="M", help="model.path: the .tflite to run")
    p.add_argument(
        "--status-file", metavar="FILE", help="service.status_file: JSON status written periodically"
    )
    p.add_argument(
        "--set",
        metavar="SECTION.KEY=VALUE",
        action="append",
        default=[],
        help="override any config key (repeatable)",
    )


def build_config(args: argparse.Namespace) -> Config:
    """The configuration from the arguments (`common.config_from_args`), checked for what `run` needs."""
    cfg = config_from_args(args)
    if not cfg.camera.source:
        raise ConfigError("camera.source is empty: pass --source DEVICE_OR_VIDEO or set it in the config")
    if cfg.camera.source.strip().lower().startswith("stream:"):
        from payload.service.stream import parse_stream_address

        try:
            parse_stream_address(cfg.camera.source)
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
    if cfg.mavlink.connection:
        from payload.mavlink.connection import parse_connection

        parse_connection(cfg.mavlink.connection)
    return cfg


def check_model(path: Path) -> None:
    """A corrupt model or one the pipeline cannot feed stops start-up (exit 2), not the running service."""
    from payload.model.backend import TensorSpec
    from payload.model.metadata import load_metadata
    from payload.model.reader import load_model
    from payload.perception.preprocess import check_input_spec

    graph = load_model(path, validate=False)  # ops numpy lacks may still run on LiteRT or the TPU
    if len(graph.inputs) != 1:
        raise ModelError(f"model {path} has {len(graph.inputs)} inputs; the pipeline needs exactly one")
    t = graph.input_tensors()[0]
    try:
        check_input_spec(TensorSpec(t.name, tuple(t.shape), t.dtype, 0.0, 0), load_metadata(path).channels)
    except ModelError as exc:
        raise ModelError(f"model {path}: {exc}") from None


def recipes_for(cfg: Config, path: Path) -> list:
    """The primary backend, then its CPU fallbacks."""
    from payload.service.inference import BackendSpec

    spec = BackendSpec(str(path), cfg.model.backend, cfg.model.threads, cfg.model.edgetpu_device)
    return [spec, *spec.cpu_fallbacks()]


def main(args: argparse.Namespace) -> int:
    """Run `payload run`: check the configuration and model, then serve until stopped."""
    if getattr(args, "verbose", 0) == 0:
        logging.getLogger("payload").setLevel(logging.INFO)
    cfg = build_config(args)
    path = model_path(cfg)
    check_model(path)
    if getattr(args, "verbose", 0) == 0:  # FFmpeg's own lines on every camera retry; -v keeps them
        os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
    from payload.model.metadata import load_metadata
    from payload.perception.pipeline import settings_from_config
    from payload.service.app import Service

    meta = load_metadata(path)
    settings_from_config(cfg.perception, meta)  # bad thresholds are a start-up error, not a runtime one
    service = Service(cfg, recipes=recipes_for(cfg, path), meta=meta)
    return asyncio.run(service.run())
