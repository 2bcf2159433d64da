"""The one typed configuration: sections as dataclasses, loaded from TOML, every key overridable.

`load_config(path, overrides)` reads a TOML file (optional) and applies `section.key=value`
overrides (from `--set` or from dedicated CLI flags). Unknown keys and wrongly typed values raise
`ConfigError` naming the key. `default_toml()` renders the commented default file.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from payload.errors import ConfigError
from payload.model import BACKEND_KINDS


@dataclass
class ModelConfig:
    """Which model runs where."""

    path: str = ""  # empty: the bundled default in models/
    backend: str = "auto"  # auto | edgetpu | litert | numpy
    threads: int = 2  # CPU threads for litert
    edgetpu_device: str = ""  # e.g. "usb:0", "pci:0"; empty: first found
    watchdog_s: float = 5.0  # a stuck invoke longer than this restarts the backend
    max_restarts: int = 3  # consecutive failures before falling back to the CPU backend


@dataclass
class PerceptionConfig:
    """Thresholds, E1/E2 post-processing, site verdict and landing-pixel choice."""

    theta_safe: float = -1.0  # P(safe) >= theta_safe counts as safe; < 0: from model metadata
    theta_danger: float = -1.0  # P(danger) >= theta_danger counts as danger; < 0: 1 - theta_safe
    e1: bool = True  # box blur of the unsafe mask
    e1_kernel: int = 0  # odd box side; 0: from model metadata (the paper's 15 when it has none)
    e1_threshold: float = 0.1  # E1 rejects a pixel when more than this fraction of its box is unsafe
    e2: bool = True  # temporal history of unsafe classifications
    e2_history: int = 0  # frames; 0: from model metadata (the paper's 5 when it has none)
    e2_register: bool = False  # live: warp the E2 window onto the ground with the vehicle's pose
    square: float = 0.25  # central square side: fraction of the shorter side if <= 1, else pixels
    min_clearance_px: float = 8.0  # minimum distance of the landing pixel to any unsafe pixel
    min_clearance_m: float = 0.0  # > 0: derive the pixel clearance from altitude and intrinsics
    hysteresis_px: float = 16.0  # keep the previous landing pixel unless a better one is this much better
    ample_clearance_px: float = 128.0  # clearance that is enough: the nearest pixel with it wins (0: off)
    ample_clearance_m: float = 3.0  # > 0: the same in metres, used whenever the height is known
    hold_target_s: float = 2.0  # keep a sent target's ground point while roomy, this long (0: off)
    max_divert_m: float = 20.0  # in a landing mode, no target farther than this from where it began (0: off)
    commit_height_m: float = 4.0  # at or below this height keep the held site or send nothing (0: off)


@dataclass
class FrameGateConfig:
    """Frame-quality gate: frames the model cannot be trusted on are unsafe (benchmarks/frame_gate.py)."""

    enabled: bool = True  # false only for synthetic test scenes, never in flight
    dark_level: int = 10  # grey level at or below which a pixel counts as clipped dark
    bright_level: int = 245  # grey level at or above which a pixel counts as clipped bright
    max_dark_fraction: float = 0.4  # more clipped-dark pixels than this: underexposed
    max_bright_fraction: float = 0.4  # more clipped-bright pixels than this: overexposed
    min_contrast: float = 4.0  # grey-level standard deviation (320 px working copy)
    min_detail: float = 2.0  # mean |Laplacian| (320 px working copy): lower is too flat or blurred
    min_correlation: float = 0.3  # neighbour correlation: lower is pixel noise, not a scene
    min_isotropy: float = 0.1  # min/max of the x and y gradients: lower is 1-D stripes
    max_flat_blocks: float = 0.45  # fraction of flat 8x8 blocks (48 px at 1080p): decode damage
    max_tear: float = 25.0  # largest row-to-row jump over the median one: a torn frame
    frozen_s: float = 1.0  # an unchanged picture for longer than this is frozen; 0: no check
    frozen_max_diff: float = 0.05  # mean |difference| (grey levels) that still counts as unchanged


@dataclass
class CameraConfig:
    """Frame source and pinhole intrinsics (of the source resolution)."""

    source: str = ""  # /dev/video0, 0, rtsp://..., GStreamer pipeline, picamera2, stream:HOST:PORT, a file
    loop: bool = False  # loop a video file source
    width: int = 0  # requested capture size; 0: the source's own
    height: int = 0
    fps: float = 0.0  # requested capture rate; 0: the source's own
    hfov_deg: float = 62.2  # used when fx/fy are 0
    fx: float = 0.0
    fy: float = 0.0
    cx: float = 0.0  # 0: image centre
    cy: float = 0.0
    distortion: list[float] = field(default_factory=list)  # OpenCV k1,k2,p1,p2[,k3]
    mount_roll_deg: float = 0.0  # camera mount attitude relative to the body (FRD)
    mount_pitch_deg: float = -90.0  # -90: looking straight down
    mount_yaw_deg: float = 0.0
    use_gimbal_attitude: bool = True  # use GIMBAL_DEVICE_ATTITUDE_STATUS / MOUNT_STATUS when received
    latency_ms: float = 0.0  # exposure happens this long before read() returns (RTSP/GStreamer buffers)


@dataclass
class MavlinkConfig:
    """The link to the autopilot and what LANDING_TARGET looks like on it."""

    connection: str = ""  # /dev/ttyAMA0:921600, udpout:127.0.0.1:14550, tcp:host:port; empty: none
    source_component: int = 191  # MAV_COMP_ID_ONBOARD_COMPUTER
    target_system: int = 0  # 0: latch from the autopilot's heartbeat
    frame: str = "BODY_FRD"  # BODY_FRD | LOCAL_FRD
    px4_mode: str = "off"  # off | tangents | local_ned
    max_target_age_ms: float = 250.0  # never send a target older than this
    heartbeat_hz: float = 1.0
    telemetry_hz: float = 20.0  # requested rate of attitude/gimbal/distance/position


@dataclass
class LimitsConfig:
    """Plausibility bounds: telemetry outside them is ignored, a target outside them is not sent."""

    min_height_m: float = 0.3  # rangefinder / relative altitude below this: not a height
    max_height_m: float = 150.0  # ... above this: not a height (e.g. relative_alt = INT32_MAX)
    max_tilt_deg: float = 45.0  # vehicle roll or pitch beyond this: no target
    max_off_nadir_deg: float = 50.0  # target ray further than this from straight down: no target
    max_off_axis_deg: float = 50.0  # target ray further than this from the camera axis: no target
    max_distance_m: float = 200.0  # slant range to the target beyond this: no target
    gimbal_match_ms: float = 100.0  # a gimbal sample must lie this close to the exposure time


@dataclass
class ServiceConfig:
    """Health reporting of the live service."""

    status_period_s: float = 10.0  # one-line status to the log
    status_file: str = ""  # machine-readable JSON status; empty: none
    statustext_min_interval_s: float = 5.0
    stall_s: float = 2.0  # no frame judged for this long while frames arrive: HEARTBEAT CRITICAL


@dataclass
class Config:
    model: ModelConfig = field(default_factory=ModelConfig)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    frame_gate: FrameGateConfig = field(default_factory=FrameGateConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    mavlink: MavlinkConfig = field(default_factory=MavlinkConfig)
    limits: LimitsConfig = field(default_factory=LimitsConfig)
    service: ServiceConfig = field(default_factory=ServiceConfig)


def _convert(key: str, value: Any, hint: Any) -> Any:
    """Check/convert `value` to the field's type; strings (from the CLI) are parsed."""
    origin = typing.get_origin(hint)
    if hint is bool:
        if isinstance(value, str):
            low = value.strip().lower()
            if low in ("1", "true", "yes", "on"):
                return True
            if low in ("0", "false", "no", "off"):
                return False
        elif isinstance(value, bool):
            return value
        raise ConfigError(f"config key {key}: expected true/false, got {value!r}")
    if hint is int:
        if isinstance(value, bool):
            raise ConfigError(f"config key {key}: expected an integer, got {value!r}")
        try:
            if isinstance(value, str):
                return int(value.strip(), 0)
            if isinstance(value, int):
                return value
        except ValueError:
            pass
        raise ConfigError(f"config key {key}: expected an integer, got {value!r}")
    if hint is float:
        if isinstance(value, bool):
            raise ConfigError(f"config key {key}: expected a number, got {value!r}")
        try:
            if isinstance(value, int | float | str) and math.isfinite(number := float(value)):
                return number  # nan would slip through every range check (nan > limit is False)
        except ValueError:
            pass
        raise ConfigError(f"config key {key}: expected a finite number, got {value!r}")
    if hint is str:
        if isinstance(value, str):
            return value
        raise ConfigError(f"config key {key}: expected a string, got {value!r}")
    if origin is list:
        (item,) = typing.get_args(hint)
        if isinstance(value, str):
            value = [v for v in value.replace(",", " ").split() if v]
        if not isinstance(value, list):
            raise ConfigError(f"config key {key}: expected a list, got {value!r}")
        return [_convert(f"{key}[{i}]", v, item) for i, v in enumerate(value)]
    if isinstance(hint, types.UnionType):
        raise ConfigError(f"config key {key}: unsupported type")  # not used by the sections
    raise ConfigError(f"config key {key}: unsupported type {hint}")


def _section_hints(section: Any) -> dict[str, Any]:
    return typing.get_type_hints(type(section))


def set_value(cfg: Config, dotted: str, value: Any) -> None:
    """Set `section.key` from a TOML value or a CLI string, validating it."""
    parts = dotted.split(".")
    if len(parts) != 2:
        raise ConfigError(f"config key {dotted!r}: expected SECTION.KEY (e.g. model.backend)")
    sec_name, key = parts
    section = getattr(cfg, sec_name, None) if sec_name in _section_names() else None
    if section is None:
        raise ConfigError(f"unknown config section {sec_name!r} (known: {', '.join(_section_names())})")
    hints = _section_hints(section)
    if key not in hints:
        raise ConfigError(f"unknown config key {dotted!r} (known in [{sec_name}]: {', '.join(hints)})")
    setattr(section, key, _convert(dotted, value, hints[key]))


def _section_names() -> list[str]:
    return [f.name for f in dataclasses.fields(Config)]


def parse_override(text: str) -> tuple[str, str]:
    """`section.key=value` -> (dotted key, raw value)."""
    if "=" not in text:
        raise ConfigError(f"override {text!r}: expected SECTION.KEY=VALUE")
    key, value = text.split("=", 1)
    return key.strip(), value


def load_config(path: str | Path | None = None, overrides: typing.Iterable[tuple[str, Any]] = ()) -> Config:
    """Defaults, then the TOML file (if given), then overrides; validated, errors name the key."""
    cfg = Config()
    if path:
        p = Path(path)
        try:
            data = tomllib.loads(p.read_text())
        except FileNotFoundError:
            raise ConfigError(
                f"config file {p} not found (print a default with `payload config --default`)"
            ) from None
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"config file {p}: cannot read ({exc})") from None
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"config file {p}: invalid TOML ({exc})") from None
        for sec_name, table in data.items():
            if not isinstance(table, dict):
                raise ConfigError(f"config file {p}: {sec_name!r} must be a [section] table")
            for key, value in table.items():
                set_value(cfg, f"{sec_name}.{key}", value)
    for key, value in overrides:
        set_value(cfg, key, value)
    validate(cfg)
    return cfg


_CHOICES = {
    "model.backend": BACKEND_KINDS,
    "mavlink.frame": ("BODY_FRD", "LOCAL_FRD"),
    "mavlink.px4_mode": ("off", "tangents", "local_ned"),
}


def check_threshold(value: float, what: str, hint: str = "") -> float:
    """`value` if it is a probability threshold in [0, 1] (NaN is not); else ConfigError naming `what`.

    The one range check of θs / θd, whether they come from a config file, a flag or model metadata:
    a bad threshold could call every pixel safe.
    """
    if not 0.0 <= value <= 1.0:
        raise ConfigError(f"{what}: {value} is outside [0, 1]{hint}")
    return float(value)


OFF_AT_ZERO = ("ample_clearance_px", "ample_clearance_m", "hold_target_s", "max_divert_m", "commit_height_m")


def validate_perception(p: PerceptionConfig) -> None:
    """Range checks of the [perception] section (also used where a section is built in code)."""
    for name in ("theta_safe", "theta_danger"):
        v = getattr(p, name)
        if not v < 0:  # negative: the model's default
            check_threshold(v, f"config key perception.{name}", " (negative: model default)")
    if not 0.0 <= p.e1_threshold < 1.0:
        raise ConfigError(f"config key perception.e1_threshold: {p.e1_threshold} must be in [0, 1)")
    if p.e1_kernel != 0 and (p.e1_kernel < 1 or p.e1_kernel % 2 == 0):
        raise ConfigError(
            f"config key perception.e1_kernel: {p.e1_kernel} must be an odd number >= 1 (0: model default)"
        )
    if p.e2_history < 0:
        raise ConfigError(f"config key perception.e2_history: {p.e2_history} must be >= 1 (0: model default)")
    if p.square <= 0:
        raise ConfigError(f"config key perception.square: {p.square} must be > 0")
    for name in OFF_AT_ZERO:
        v = getattr(p, name)
        if not v >= 0:  # also NaN
            raise ConfigError(f"config key perception.{name}: {v} must be >= 0 (0: off)")


def validate_frame_gate(g: FrameGateConfig) -> None:
    """Range checks of the [frame_gate] section."""
    for name in ("max_dark_fraction", "max_bright_fraction", "max_flat_blocks", "min_isotropy"):
        if not 0.0 <= getattr(g, name) <= 1.0:
            raise ConfigError(f"config key frame_gate.{name}: {getattr(g, name)} must be in [0, 1]")
    if not 0 <= g.dark_level < g.bright_level <= 255:
        raise ConfigError("config keys frame_gate.dark_level / bright_level: need 0 <= dark < bright <= 255")
    if not -1.0 <= g.min_correlation <= 1.0:
        raise ConfigError(f"config key frame_gate.min_correlation: {g.min_correlation} must be in [-1, 1]")
    for name in ("min_contrast", "min_detail", "max_tear", "frozen_s", "frozen_max_diff"):
        if getattr(g, name) < 0:
            raise ConfigError(f"config key frame_gate.{name}: {getattr(g, name)} must be >= 0")


def validate_limits(lim: LimitsConfig) -> None:
    """Range checks of the [limits] section."""
    if not 0 < lim.min_height_m < lim.max_height_m:
        raise ConfigError("config keys limits.min_height_m / max_height_m: need 0 < min < max")
    for name in ("max_tilt_deg", "max_off_nadir_deg", "max_off_axis_deg"):
        if not 0 < getattr(lim, name) < 90:
            raise ConfigError(f"config key limits.{name}: {getattr(lim, name)} must be in (0, 90)")
    for name in ("max_distance_m", "gimbal_match_ms"):
        if getattr(lim, name) <= 0:
            raise ConfigError(f"config key limits.{name}: {getattr(lim, name)} must be > 0")


def validate(cfg: Config) -> None:
    """Range and choice checks that types alone do not catch."""
    for dotted, choices in _CHOICES.items():
        sec, key = dotted.split(".")
        value = getattr(getattr(cfg, sec), key)
        if value not in choices:
            raise ConfigError(f"config key {dotted}: {value!r} is not one of {', '.join(choices)}")
    validate_perception(cfg.perception)
    validate_frame_gate(cfg.frame_gate)
    validate_limits(cfg.limits)
    if cfg.camera.latency_ms < 0:
        raise ConfigError(f"config key camera.latency_ms: {cfg.camera.latency_ms} must be >= 0")
    if cfg.model.watchdog_s <= 0:
        raise ConfigError(f"config key model.watchdog_s: {cfg.model.watchdog_s} must be > 0")
    if cfg.mavlink.max_target_age_ms <= 0:
        raise ConfigError("config key mavlink.max_target_age_ms: must be > 0")
    rates = ("mavlink.heartbeat_hz", "mavlink.telemetry_hz", "service.status_period_s", "service.stall_s")
    for dotted in rates:
        sec, key = dotted.split(".")
        if getattr(getattr(cfg, sec), key) <= 0:
            raise ConfigError(f"config key {dotted}: must be > 0")
    if cfg.model.threads < 1:
        raise ConfigError(f"config key model.threads: {cfg.model.threads} must be >= 1")
    if cfg.model.max_restarts < 1:
        raise ConfigError(f"config key model.max_restarts: {cfg.model.max_restarts} must be >= 1")
    if not 1 <= cfg.mavlink.source_component <= 255 or not 0 <= cfg.mavlink.target_system <= 255:
        raise ConfigError(
            "config keys mavlink.source_component (1..255) / mavlink.target_system (0..255): out of range"
        )


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(v)


def default_toml() -> str:
    """The default configuration as a commented TOML file (comments from the field comments above)."""
    import inspect

    lines = ["# payload configuration. Every key can also be set with --set SECTION.KEY=VALUE.", ""]
    cfg = Config()
    for sec_field in dataclasses.fields(Config):
        section = getattr(cfg, sec_field.name)
        cls = type(section)
        doc = (cls.__doc__ or "").strip().splitlines()[0]
        lines.append(f"# {doc}")
        lines.append(f"[{sec_field.name}]")
        comments = _field_comments(inspect.getsource(cls))
        for f in dataclasses.fields(cls):
            line = f"{f.name} = {_toml_value(getattr(section, f.name))}"
            if f.name in comments:
                line = f"{line:<40} # {comments[f.name]}"
            lines.append(line)
        lines.append("")
    return "\n".join(lines)


def _field_comments(source: str) -> dict[str, str]:
    out: dict[str, str] = {}
    for raw in source.splitlines():
        s = raw.strip()
        if ":" in s and "#" in s and not s.startswith(("#", '"')):
            name = s.split(":", 1)[0].strip()
            if name.isidentifier():
                out[name] = s.split("#", 1)[1].strip()
    return out
