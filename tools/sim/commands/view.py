"""`python -m tools.sim view`: what payload sees and decides at one pose over a scene, without SITL.

The camera simulator's frame at a level pose (fixed nadir mount), run through payload's own
`Perception` with the model (its E2 window filled with that frame; the landing clearances in
metres at that height, as the live service's decision asks them), beside the scene's labels: the
unsafe map payload would act on, its landing pixel and clearance, and whether the ground there is
really safe. For explaining a flight (why did the vehicle go there?) in seconds instead of minutes.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .common import fail, model_or_shipped, scene_for, start_point

DESCRIPTION = None  # the --help text is the options alone


@dataclass(frozen=True)
class ViewResult:
    """One pose's decision: landing pixel (None: no site), its ground point and truth, the share of
    the view payload calls unsafe and the share the labels call unsafe."""

    landing_px: tuple[float, float] | None
    clearance_px: float | None
    landing_ne: tuple[float, float] | None
    landing_safe: bool | None
    landing_clearance_m: float | None
    unsafe_fraction: float
    truth_unsafe_fraction: float
    gate_reason: str
    image: np.ndarray
    unsafe: np.ndarray
    truth_safe: np.ndarray


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The `view` options."""
    p.add_argument(
        "--scene", default="procedural", help="as for fly (procedural, pad, survey:, ortho:, files)"
    )
    p.add_argument("--seed", type=int, default=0, help="scene seed and default start point (as fly)")
    p.add_argument(
        "--at", help="pose N,E in m from home (default: the seed's start point; a negative N: --at=-12,5)"
    )
    p.add_argument("--alt", type=float, default=12.0, help="height above the ground, m")
    p.add_argument("--model", type=Path, help="model .tflite (default: the shipped model)")
    p.add_argument("--backend", default="auto", help="payload model.backend")
    p.add_argument("--out", type=Path, help="write view | payload's unsafe map | the labels here (PNG)")


@contextmanager
def judge(model: Path, backend: str = "auto") -> Iterator[Callable[..., ViewResult]]:
    """A `decide(scene, north, east, alt)` over one opened model (for many views); closes it after."""
    from payload.model.backends import open_backend
    from payload.model.metadata import load_metadata

    be = open_backend(model, backend)
    try:
        meta = load_metadata(model)
        yield lambda scene, north, east, alt: _decide(scene, north, east, alt, be, meta)
    finally:
        be.close()


def decide_at(scene, north: float, east: float, alt: float, model: Path, backend: str = "auto") -> ViewResult:
    """Render the view at (north, east, alt) level and heading north, and run payload on it."""
    with judge(model, backend) as decide:
        return decide(scene, north, east, alt)


def _decide(scene, north: float, east: float, alt: float, be, meta) -> ViewResult:
    """One view through a fresh `Perception` (its E2 window filled with that frame) on backend `be`."""
    import cv2

    from payload.config import FrameGateConfig, PerceptionConfig
    from payload.perception.pipeline import Perception
    from payload.service.decision import clearance_px_at

    from ..camera import CameraModel, Pose, ground_point, render

    cam = CameraModel()
    pose = Pose(north, east, -alt, 0.0, 0.0, 0.0)
    image, truth = render(scene, pose, cam, np.random.default_rng(0))
    cfg = PerceptionConfig()
    perception = Perception(meta, cfg, be.input, FrameGateConfig())
    result = be.infer(perception.preprocess(image))
    fx = float(cam.k[0, 0])  # the clearances in metres at this height, as the live service asks them
    min_clear = clearance_px_at(cfg.min_clearance_m, alt, fx)
    ample = clearance_px_at(cfg.ample_clearance_m, alt, fx)
    for k in range(perception.settings.e2_history):  # the same frame fills the E2 window
        d = perception.decide(result, 0.1 * k, image.shape, min_clear, ample_clearance_px=ample, frame=image)
    unsafe = cv2.resize(
        d.unsafe_mask.astype(np.uint8), (cam.width, cam.height), interpolation=cv2.INTER_NEAREST
    ).astype(bool)
    landing_ne = safe = clear = None
    if d.landing_px is not None:
        landing_ne = ground_point(pose, cam, *d.landing_px)
        if landing_ne is not None:
            safe, clear = scene.lookup(*landing_ne)
    return ViewResult(
        d.landing_px,
        d.clearance_px,
        landing_ne,
        safe,
        clear,
        float(unsafe.mean()),
        float((~truth).mean()),
        d.gate_reason,
        image,
        unsafe,
        truth,
    )


def picture(r: ViewResult) -> np.ndarray:
    """The view, payload's unsafe map (red) with its landing pixel (green), the labels' unsafe (red)."""
    import cv2

    def tint(mask: np.ndarray) -> np.ndarray:
        out = r.image.copy()
        out[mask] = (0.5 * out[mask] + np.array([0, 0, 127])).astype(np.uint8)
        return out

    payload_view, truth_view = tint(r.unsafe), tint(~r.truth_safe)
    if r.landing_px is not None:
        for img in (payload_view, truth_view):
            centre = tuple(round(c) for c in r.landing_px)
            cv2.circle(img, centre, max(4, int(r.clearance_px or 0)), (0, 255, 0), 2)
    return np.hstack([r.image, payload_view, truth_view])


def main(args: argparse.Namespace) -> int:
    """Print the decision at the pose as one line; write the picture when asked."""
    from payload.errors import PayloadError

    if not args.alt > 0:
        return fail("view", f"--alt must be > 0 m, not {args.alt}")
    model = model_or_shipped(args.model)
    if not model.is_file():
        return fail("view", f"model {model}: no such file")
    try:
        scene = scene_for(args.scene, args.seed)
        north, east = start_point(args.at, scene.name, args.seed)
    except (ValueError, OSError) as exc:
        return fail("view", str(exc))
    try:
        r = decide_at(scene, north, east, args.alt, model, args.backend)
    except (PayloadError, OSError) as exc:
        return fail("view", str(exc))
    where = f"{scene.name} at N {north:.1f} E {east:.1f}, {args.alt:g} m"
    shares = (
        f"payload calls {r.unsafe_fraction:.0%} of the view unsafe, the labels {r.truth_unsafe_fraction:.0%}"
    )
    if r.landing_px is None:
        why = f"frame rejected: {r.gate_reason}" if r.gate_reason else "no pixel is safe enough"
        print(f"{where}: no landing site ({why}); {shares}")
    else:
        truth = (
            "off the scene"
            if r.landing_ne is None
            else (
                f"N {r.landing_ne[0]:.1f} E {r.landing_ne[1]:.1f}, "
                f"{'safe' if r.landing_safe else 'UNSAFE'} (clearance {r.landing_clearance_m:.2f} m)"
            )
        )
        off = (
            float(np.hypot(r.landing_ne[0] - north, r.landing_ne[1] - east)) if r.landing_ne else float("nan")
        )
        print(
            f"{where}: landing pixel ({r.landing_px[0]:.0f}, {r.landing_px[1]:.0f}), "
            f"{off:.1f} m from below the vehicle, ground {truth}; {shares}"
        )
    if args.out:
        import cv2

        args.out.parent.mkdir(parents=True, exist_ok=True)
        if not cv2.imwrite(str(args.out), picture(r)):
            return fail("view", f"could not write {args.out}")
        print(f"wrote {args.out}")
    return 0
