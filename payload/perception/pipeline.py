"""The perception pipeline: the single place `payload replay`, `payload validate` and the service use.

API (kept stable; the live service calls exactly this)::

    p = Perception(meta: ModelMetadata, cfg: PerceptionConfig, input_spec: TensorSpec)
    x = p.preprocess(frame)                 # uint8 BGR/BGRA/gray frame, any size -> model input
                                            # (input dtype, shape of input_spec incl. batch dim)
    d = p.decide(result, timestamp, frame.shape, min_clearance_px=None, frame=frame) -> FrameDecision
    p.reset()                               # new flight/video: clears E2 history, vote, hysteresis

`decide` runs, in order: the frame-quality gate (`frame_gate`, on `frame` when given: a frame
that fails is judged wholly unsafe, so it has no landing pixel, votes unsafe and stays in the E2
window as unsafe; `FrameDecision.gate_reason` says why) -> probabilities (P(safe), P(danger) from
metadata class order) -> masks
(θs, θd; uncertain is unsafe) -> E1 box blur -> E2 temporal history -> central-square verdict and
running safety prediction -> landing pixel. Its state (E2 window, vote, previous landing pixel)
advances once per call, so call it once per processed frame, in order.

`min_clearance_px` (source pixels) overrides `cfg.min_clearance_px` for this frame; the service
passes `landing.clearance_px_from_metres(cfg.min_clearance_m, range_m, fx)` when
`cfg.min_clearance_m > 0`, and the same for `ample_clearance_px` (clearance that is enough: the
pixel nearest `reference_px`, where the vehicle is, with it is chosen, see `landing`; the
service passes the pixel that looks straight down, replay none: the image centre). The service also
passes `held_px` (its last target's ground point seen in this frame) and `ground_view` (this
frame's source pixel -> ground homography, which registers the E2 window; see `e2`). All
user-facing lengths (square side when > 1, clearances, hysteresis) are in source pixels; they are
converted to mask pixels conservatively (the larger of the two axis scales), and reported clearances
back with the smaller one.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from payload.config import (
    ConfigError,
    FrameGateConfig,
    PerceptionConfig,
    check_threshold,
    validate_perception,
)
from payload.errors import InputError, ModelError
from payload.model.backend import InferenceResult, TensorSpec
from payload.model.metadata import ModelMetadata
from payload.perception import landing, masks, preprocess, probabilities, verdict
from payload.perception.e1 import box_blur_unsafe
from payload.perception.e2 import TemporalHistory
from payload.perception.frame_gate import FrameGate


@dataclass
class FrameDecision:
    """What the pipeline concluded about one frame.

    `landing_px`: (u, v) in source pixel coordinates, or None when nothing is safe enough;
    `clearance_px`: its clearance in source pixels (None with no landing pixel); `unsafe_mask`:
    bool at model output resolution, after E1/E2; `square_box`: the central square in source pixels
    (u0, v0, u1, v1, pixel edges); `geometry`: the source <-> mask coordinate map.
    """

    index: int
    timestamp: float
    safe_fraction: float
    square_safe: bool
    safety_prediction: float
    landing_px: tuple[float, float] | None
    clearance_px: float | None
    unsafe_mask: np.ndarray
    timings_ms: dict[str, float] = field(default_factory=dict)
    square_box: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    geometry: preprocess.CropGeometry | None = None
    danger_mask: np.ndarray | None = None  # confidently dangerous pixels (before E1/E2), for overlays
    gate_reason: str = ""  # why the frame gate rejected this frame ("" when it passed)
    p_safe: np.ndarray | None = None  # the planes this decision was made from (validate's θs sweep
    p_danger: np.ndarray | None = None  # judges other settings on exactly these)

    @property
    def square_scale(self) -> float:
        """Mask pixels per source pixel for the central square (see `square_scale`)."""
        return square_scale(self.geometry) if self.geometry is not None else 1.0


@dataclass(frozen=True)
class PostSettings:
    """One post-processing setting: thresholds, E1, E2, central square (defaults: `PerceptionConfig`'s)."""

    theta_safe: float
    theta_danger: float
    e1: bool = PerceptionConfig.e1
    e1_kernel: int = PerceptionConfig.e1_kernel
    e1_threshold: float = PerceptionConfig.e1_threshold
    e2: bool = PerceptionConfig.e2
    e2_history: int = PerceptionConfig.e2_history
    square: float = PerceptionConfig.square  # fraction of the shorter mask side if <= 1, else source pixels


def settings_from_config(cfg: PerceptionConfig, meta: ModelMetadata) -> PostSettings:
    """Resolve the model-dependent settings: defaults < model metadata < config file < --set/flags.

    A config value left at its "from the model" sentinel (θs/θd negative, e1_kernel/e2_history 0)
    takes the metadata's value (itself the paper's default when a model has no metadata); any value
    the user set wins. θd alone given defaults to 1 - θs. Bad metadata values are a `ModelError`.
    """
    validate_perception(cfg)
    if cfg.theta_safe < 0 and cfg.theta_danger < 0:
        try:  # the metadata belongs to the model: a bad value there is a model error
            ts, td = (
                check_threshold(getattr(meta, name), f"model metadata {name}", "; fix the model's .json")
                for name in ("theta_safe", "theta_danger")
            )
        except ConfigError as exc:
            raise ModelError(str(exc)) from None
    else:
        ts, td = masks.resolve_thresholds(cfg.theta_safe, cfg.theta_danger, meta.theta_safe)
    e1_kernel, e2_history = cfg.e1_kernel or meta.e1_kernel, cfg.e2_history or meta.e2_history
    if not cfg.e1_kernel and not (isinstance(e1_kernel, int) and e1_kernel >= 1 and e1_kernel % 2 == 1):
        raise ModelError(f"model metadata e1_kernel {e1_kernel!r} must be an odd integer >= 1")
    if not cfg.e2_history and not (isinstance(e2_history, int) and e2_history >= 1):
        raise ModelError(f"model metadata e2_history {e2_history!r} must be an integer >= 1")
    return PostSettings(
        float(ts), float(td), cfg.e1, e1_kernel, cfg.e1_threshold, cfg.e2, e2_history, cfg.square
    )


def square_scale(geo: preprocess.CropGeometry) -> float:
    """Mask pixels per source pixel for the central square: the smaller axis scale."""
    return min(geo.sx, geo.sy)


def square_side_mask_px(square: float, mask_px_per_source_px: float) -> float:
    """The central square's side in mask pixels (a fraction of the shorter side, or source pixels)."""
    if square <= 1:
        return square
    return max(1.0, square * mask_px_per_source_px)


class SiteEvaluator:
    """Masks, E1, E2 and the central-square vote for one setting (state: E2 window and vote)."""

    def __init__(self, settings: PostSettings) -> None:
        self.settings = settings
        self.history = TemporalHistory(settings.e2_history)
        self.vote = verdict.SiteVote()

    def reset(self) -> None:
        self.history.reset()
        self.vote.reset()

    def unsafe(
        self,
        p_safe: np.ndarray,
        p_danger: np.ndarray,
        timings: dict[str, float] | None = None,
        all_unsafe: bool = False,
        view: np.ndarray | None = None,
    ) -> np.ndarray:
        """This frame's unsafe mask after E1 and E2 (advances the E2 window); `all_unsafe`: a frame
        that cannot be trusted (the model's output is ignored; it stays in the window unregistered,
        wholly unsafe); `view`: the mask -> ground homography that registers the E2 window."""
        s = self.settings
        t0 = time.perf_counter()
        mask = masks.unsafe_mask(p_safe, p_danger, s.theta_safe, s.theta_danger)
        if all_unsafe:
            mask = np.ones_like(mask)
            view = None
        t1 = time.perf_counter()
        if s.e1:
            mask = box_blur_unsafe(mask, s.e1_kernel, s.e1_threshold)
        t2 = time.perf_counter()
        if s.e2:
            mask = self.history.push(mask, view)
        t3 = time.perf_counter()
        if timings is not None:
            timings["masks"] = (t1 - t0) * 1e3
            timings["e1"] = (t2 - t1) * 1e3
            timings["e2"] = (t3 - t2) * 1e3
        return mask

    def judge(self, unsafe: np.ndarray, side_mask_px: float) -> tuple[float, bool, float, tuple[int, ...]]:
        """(safe fraction in the square, square safe, running prediction, square box in mask pixels)."""
        box = verdict.central_square(unsafe.shape, side_mask_px)
        frac = verdict.safe_fraction(unsafe, box)
        ok = verdict.square_is_safe(frac)
        return frac, ok, self.vote.update(ok), box


class Perception:
    """Preprocessing and per-frame decisions for one model and one perception configuration."""

    def __init__(
        self,
        meta: ModelMetadata,
        cfg: PerceptionConfig,
        input_spec: TensorSpec,
        gate: FrameGateConfig | None = None,
    ) -> None:
        self.meta = meta
        self.cfg = cfg
        self.input_spec = input_spec
        self.model_h, self.model_w = preprocess.check_input_spec(input_spec, meta.channels)
        self.lut = preprocess.input_lut(meta, input_spec)
        self.settings = settings_from_config(cfg, meta)
        self.evaluator = SiteEvaluator(self.settings)
        self.gate = FrameGate(gate if gate is not None else FrameGateConfig())
        self._geometry: dict[tuple[int, int], preprocess.CropGeometry] = {}
        self._previous: tuple[float, float] | None = None  # last landing pixel, source coordinates
        self._index = 0
        self.last_preprocess_ms = 0.0

    def reset(self) -> None:
        """Forget everything temporal: E2 window, running vote, landing hysteresis, frame index."""
        self.evaluator.reset()
        self.gate.reset()
        self._previous = None
        self._index = 0

    @property
    def history_full(self) -> bool:
        """The E2 window holds `e2_history` frames (always True with E2 off): only then can a
        hazard seen in one of the last frames not be missing from the decision."""
        h = self.evaluator.history
        return not self.settings.e2 or len(h) >= h.n

    def geometry(self, frame_shape: tuple[int, ...]) -> preprocess.CropGeometry:
        """The crop geometry of a source frame shape onto the model input (cached per shape)."""
        key = (int(frame_shape[0]), int(frame_shape[1]))
        geo = self._geometry.get(key)
        if geo is None:
            geo = preprocess.crop_geometry(key[1], key[0], self.model_w, self.model_h)
            self._geometry[key] = geo
        return geo

    def preprocess(self, frame: np.ndarray) -> np.ndarray:
        """Model input (input dtype and shape, batch dim included) of a camera frame. Thread-safe."""
        t0 = time.perf_counter()
        if not isinstance(frame, np.ndarray) or frame.ndim not in (2, 3):
            shape = getattr(frame, "shape", type(frame).__name__)
            raise InputError(f"frame must be an HxW or HxWxC image array, got {shape}")
        image = preprocess.crop_resize(frame, self.geometry(frame.shape), self.meta.channels)
        image = preprocess.normalize_image(image, self.meta.input_normalization)
        out = preprocess.apply_lut(image, self.lut).reshape(self.input_spec.shape)
        self.last_preprocess_ms = (time.perf_counter() - t0) * 1e3
        return out

    def decide(
        self,
        result: InferenceResult,
        timestamp: float,
        frame_shape: tuple[int, ...],
        min_clearance_px: float | None = None,
        *,
        ample_clearance_px: float | None = None,
        reference_px: tuple[float, float] | None = None,
        held_px: tuple[float, float] | None = None,
        ground_view: np.ndarray | None = None,
        reach: Reach | None = None,
        preprocess_ms: float | None = None,
        frame: np.ndarray | None = None,
        commit: bool = False,
        hold_share: float = landing.HOLD_SHARE,
    ) -> FrameDecision:
        """Everything after inference for one frame (see the module doc). Advances the temporal state.

        Pass the source `frame` itself: without it the gate can only check the frame's size.
        `held_px`: where the ground point chosen before lies in this frame (the service projects it
        with the vehicle's pose); it is kept while it has half the ample clearance, and it replaces the
        previous frame's pixel, which a moving camera no longer sees at the same place.
        `ground_view`: the homography from this frame's source pixels to the ground plane (the
        service's, from the pose and height at the exposure); with it the E2 window is registered to
        the ground (see `e2`).
        `reach`: the divert limit (the service's, in a landing mode): only ground within its radius
        of its anchor may be chosen (its clearance still measured against the unsafe ground only:
        the limit's edge is no hazard); with no view of the ground in it, no pixel may be chosen.
        `commit`: the `held_px` pixel or nothing (`landing.choose_landing_pixel`'s commit);
        `hold_share`: the share of the ample clearance `held_px` needs to be kept."""
        timings: dict[str, float] = {
            "preprocess": self.last_preprocess_ms if preprocess_ms is None else preprocess_ms
        }
        tg = time.perf_counter()
        gate = self.gate.check(frame, timestamp, tuple(frame_shape))
        t0 = time.perf_counter()
        timings["gate"] = (t0 - tg) * 1e3
        p_safe, p_danger = probabilities.safe_danger(result.probabilities, self.meta)
        mask_h, mask_w = p_safe.shape
        geo = self.geometry(frame_shape)
        if (mask_w, mask_h) != (geo.model_w, geo.model_h):
            geo = geo.with_model_size(mask_w, mask_h)
        t1 = time.perf_counter()
        view = None if ground_view is None else np.asarray(ground_view, np.float64) @ geo.source_from_model()
        unsafe = self.evaluator.unsafe(p_safe, p_danger, timings, all_unsafe=not gate.ok, view=view)
        timings["postprocess"] = (t1 - t0) * 1e3 + timings.pop("masks")
        to_mask = max(geo.sx, geo.sy)  # mask pixels per source pixel, conservative
        t2 = time.perf_counter()
        side = square_side_mask_px(self.settings.square, square_scale(geo))
        frac, ok, prediction, box = self.evaluator.judge(unsafe, side)
        t3 = time.perf_counter()
        timings["verdict"] = (t3 - t2) * 1e3
        min_src = self.cfg.min_clearance_px if min_clearance_px is None else float(min_clearance_px)
        held = _to_model(geo, held_px)
        previous = held if held is not None else _to_model(geo, self._previous)
        ample_src = self.cfg.ample_clearance_px if ample_clearance_px is None else float(ample_clearance_px)
        choice = landing.choose_landing_pixel(
            ~unsafe,
            max(min_src, 0.0) * to_mask,
            previous,
            self.cfg.hysteresis_px * to_mask,
            max(ample_src, 0.0) * to_mask,
            _to_model(geo, reference_px),
            held,
            allowed=None if reach is None else _reachable(reach, geo, unsafe.shape),
            commit=commit,
            hold_share=hold_share,
        )
        landing_px = clearance = None
        if choice is not None:
            u, v = geo.to_source(choice.x, choice.y)
            landing_px = (float(u), float(v))
            clearance = choice.clearance / to_mask
        self._previous = landing_px
        timings["landing"] = (time.perf_counter() - t3) * 1e3
        y0, y1, x0, x1 = box
        u0, v0 = geo.to_source(x0 - 0.5, y0 - 0.5)
        u1, v1 = geo.to_source(x1 - 0.5, y1 - 0.5)
        decision = FrameDecision(
            index=self._index,
            timestamp=float(timestamp),
            safe_fraction=frac,
            square_safe=ok,
            safety_prediction=prediction,
            landing_px=landing_px,
            clearance_px=clearance,
            unsafe_mask=unsafe,
            timings_ms=timings,
            square_box=(float(u0), float(v0), float(u1), float(v1)),
            geometry=geo,
            danger_mask=masks.danger_mask(p_danger, self.settings.theta_danger),
            gate_reason=gate.reason,
            p_safe=p_safe,
            p_danger=p_danger,
        )
        self._index += 1
        return decision


@dataclass(frozen=True)
class Reach:
    """The divert limit for one frame: `view` maps this frame's source pixels to the ground's (north,
    east) (None: unknown), `anchor` is where the landing began, `radius_m` how far it may go."""

    view: np.ndarray | None
    anchor: tuple[float, float]
    radius_m: float


def _reachable(reach: Reach, geo: preprocess.CropGeometry, shape: tuple[int, int]) -> np.ndarray:
    """The mask pixels the divert limit allows (none without a view of the ground)."""
    if reach.view is None:
        return np.zeros(shape, bool)
    to_ground = np.asarray(reach.view, np.float64) @ geo.source_from_model()
    return landing.within_reach(shape, to_ground, reach.anchor, reach.radius_m)


def _to_model(geo: preprocess.CropGeometry, px: tuple[float, float] | None) -> tuple[float, float] | None:
    """A source pixel in mask coordinates, or None (none given, or not finite)."""
    if px is None or not all(np.isfinite(px)):
        return None
    x, y = geo.to_model(*px)
    return (float(x), float(y))
