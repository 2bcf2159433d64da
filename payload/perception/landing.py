"""Landing pixel: the safe pixel farthest from anything unsafe, steady from frame to frame.

Clearance of a pixel = Euclidean distance (in mask pixels, centre to centre) to the nearest unsafe
pixel, where everything outside the frame counts as unsafe (the camera cannot see it). It comes
from `cv2.distanceTransform` with the 5x5 chamfer mask (fast; within a few percent of Euclidean),
and the chosen pixel's clearance is then recomputed exactly, so the reported clearance and the
minimum-clearance test are exact.

Choice: let `best` be the largest clearance. When an `ample` clearance is given and some pixel has
it, take the pixel nearest the `reference` pixel (where the vehicle is: the pixel that looks straight
down; the image centre when not given) among those with at least that much: any such site is as
good as any other, and the nearest one moves the vehicle least, so the vehicle settles over it
(choosing the most open spot of every new view instead keeps a moving vehicle chasing a spot that
moves with the view). Two levels, so that it does settle: the reference pixel itself is kept when it
has the ample clearance (the vehicle is there); then a `held` pixel, when given, while it has
`HOLD_SHARE` of the ample clearance and the minimum (the ground point chosen before, seen in this view:
the service holds a target on the ground it picked instead of re-choosing it whenever a new view of a
moving camera trims its room a little); otherwise the target is the nearest pixel with
`AMPLE_MARGIN` times as much (a point on the edge of the ample ground would drop out of it with the
next view's small changes, and the vehicle would creep after it); only when none has that much, the
nearest with the ample clearance. The ample clearance is capped at `AMPLE_VIEW_SHARE` of half the
view's short side (never below the minimum): low over the ground a clearance in metres can exceed
anything the view holds, and the rule would fall back to the most open spot, and walk. Otherwise
(nothing has the ample clearance, or none is given): with a previous choice whose exact clearance is
still >= the minimum and >= best - hysteresis, keep it (the target does not jump between similar
sites); else take, among pixels within `TIE_PX` of `best`, the one nearest the image centre. None
when no pixel has the minimum clearance (nothing safe is never a target).

Committed (`commit`, the service's commit height): the held pixel or nothing. Low over the ground a
view is a few metres wide and re-choosing in it walks the vehicle after a site that moves with
each view (docs/sim.md, round 17: a 15 m walk at 3 m); the site chosen higher up, with a wider view,
is kept while it is still seen safe with the minimum clearance, and nothing else is offered. Just
above the commit height the service passes a `hold_share` of 1: the held pixel is kept only with the
full ample clearance, so the site it commits to had all of it in the last wider views (docs/sim.md,
round 19: a point held on half the room, then committed, touched down in a bush's margin).

An `allowed` mask (the service's divert limit) bounds where the pixel may lie; the clearance is
still measured against the unsafe ground and the frame's outside only. The limit's edge is no
hazard: counted as one, it trimmed the room of every site near it, so that low over the ground,
with little of the view inside the limit, a site there went in and out of "safe enough" from one
frame to the next and ArduPilot paused its descent over it (docs/sim.md, round 16).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

TIE_PX = 0.5  # clearances this close to the best count as equal: tie-break toward the centre
AMPLE_CANDIDATES = 32  # nearest-to-centre candidates checked exactly before falling back
# The 5x5 chamfer transform never rates a pixel below this share of its Euclidean clearance: each of
# its steps costs at least 0.982 of its length (OpenCV's a = 1, b = 1.4, c = 2.1969; 2.1969 / sqrt 5).
CHAMFER_FLOOR = 0.98
AMPLE_MARGIN = 1.25  # a target to move to has this times the ample clearance (see the module doc)
AMPLE_VIEW_SHARE = 0.75  # the ample clearance is at most this share of the view's half short side
HOLD_SHARE = 0.5  # a held target is kept while it has this share of the ample clearance (and the minimum)


@dataclass(frozen=True)
class LandingChoice:
    """A landing pixel in mask coordinates (x = column, y = row) and its exact clearance in mask pixels."""

    x: int
    y: int
    clearance: float


def clearance_px_from_metres(metres: float, distance_m: float, focal_px: float) -> float:
    """Pinhole: a ground length `metres` at `distance_m` along the optical axis spans this many pixels."""
    if distance_m <= 0 or focal_px <= 0:
        raise ValueError(f"distance {distance_m} m and focal length {focal_px} px must be > 0")
    return metres * focal_px / distance_m


def within_reach(
    shape: tuple[int, int], to_ground: np.ndarray, anchor: tuple[float, float], radius: float
) -> np.ndarray:
    """Boolean [H, W] mask of the pixels whose ground point lies within `radius` of `anchor`.

    `to_ground` is the 3x3 homography from pixel (x, y, 1) to the ground's (north, east, 1), the
    service's view of flat ground; a pixel that maps through the horizon is out of reach."""
    h, w = shape
    xs, ys = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    m = np.asarray(to_ground, np.float64)
    den = m[2, 0] * xs + m[2, 1] * ys + m[2, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        n = (m[0, 0] * xs + m[0, 1] * ys + m[0, 2]) / den - anchor[0]
        e = (m[1, 0] * xs + m[1, 1] * ys + m[1, 2]) / den - anchor[1]
        reach = n * n + e * e <= radius * radius
    # the sign of the denominator tells the ground in front of the camera from the mirror behind it
    centre = m[2, 0] * (w - 1) / 2.0 + m[2, 1] * (h - 1) / 2.0 + m[2, 2]
    return reach & (den * np.sign(centre) > 0)


def clearance_map(safe: np.ndarray) -> np.ndarray:
    """Approximate clearance (float32, mask pixels) of every pixel; 0 on unsafe pixels."""
    return _transform(safe, 5)


def _precise_map(safe: np.ndarray) -> np.ndarray:
    """Euclidean clearance (float32) of every pixel; 0 on unsafe pixels."""
    return _transform(safe, cv2.DIST_MASK_PRECISE)


def _transform(safe: np.ndarray, mask: int) -> np.ndarray:
    """OpenCV's L2 distance transform of `safe` with the outside of the frame counting as unsafe."""
    padded = cv2.copyMakeBorder(
        np.ascontiguousarray(safe).view(np.uint8), 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0
    )
    return cv2.distanceTransform(padded, cv2.DIST_L2, mask)[1:-1, 1:-1]


def exact_clearance(safe: np.ndarray, x: int, y: int, guess: float = 0.0) -> float:
    """Exact Euclidean clearance of pixel (x, y): nearest unsafe pixel or the frame's outside.

    Searches a window around the pixel, starting from the radius `guess` (e.g. the chamfer
    estimate) and widening until the answer cannot lie outside it.
    """
    if not safe[y, x]:
        return 0.0
    h, w = safe.shape
    edge = float(min(x + 1, y + 1, w - x, h - y))  # distance to the first pixel outside the frame
    r = math.ceil(min(guess * 1.1 + 2.0, edge))
    while True:
        y0, y1, x0, x1 = max(0, y - r), min(h, y + r + 1), max(0, x - r), min(w, x + r + 1)
        ys, xs = np.nonzero(~safe[y0:y1, x0:x1])
        if ys.size:
            d = float(np.sqrt(np.min((ys + y0 - y) ** 2 + (xs + x0 - x) ** 2)))
            if d <= r or r >= edge:  # anything outside the window is farther than r
                return min(d, edge)
            r = math.ceil(min(d, edge))
        elif r >= edge:
            return edge
        else:
            r = math.ceil(min(2 * r + 4, edge))


def choose_landing_pixel(
    safe: np.ndarray,
    min_clearance: float,
    previous: tuple[float, float] | None = None,
    hysteresis: float = 0.0,
    ample: float = 0.0,
    reference: tuple[float, float] | None = None,
    held: tuple[float, float] | None = None,
    allowed: np.ndarray | None = None,
    commit: bool = False,
    hold_share: float = HOLD_SHARE,
) -> LandingChoice | None:
    """The landing pixel of a boolean safe mask (see module doc), or None. Lengths in mask pixels;
    `allowed` (boolean, the mask's shape): where the pixel may lie (None: anywhere). `commit`: the
    `held` pixel is the only candidate, kept while it has the minimum clearance, else None (low over
    the ground the service does not choose a new site: see `perception.commit_height_m`).
    `hold_share`: the share of the ample clearance the `held` pixel needs to be kept (the service
    asks for all of it just above its commit height, so that it commits only to a roomy site)."""
    if not safe.any():
        return None
    dist = _within(clearance_map(safe), allowed)
    best = float(dist.max())
    if best <= 0:  # nothing safe where the pixel may lie
        return None
    if commit:
        kept = _exact_at(safe, dist, held) if held is not None else None
        return kept if kept is not None and kept.clearance >= min_clearance else None
    h, w = safe.shape
    if ample > 0:
        ample = min(ample, AMPLE_VIEW_SHARE * min(h, w) / 2.0)  # what the view can hold
        need = max(ample, min_clearance)  # the ample clearance, never below the minimum
        choice = _nearest_ample(safe, dist, need, reference, held, min_clearance, hold_share)
        if choice is not None:
            return choice
    if previous is not None:
        kept = _exact_at(safe, dist, previous)
        if kept is not None and kept.clearance >= min_clearance and kept.clearance >= best - hysteresis:
            return kept
    ys, xs = np.nonzero(dist >= best - TIE_PX)
    order = np.argsort((xs - (w - 1) / 2.0) ** 2 + (ys - (h - 1) / 2.0) ** 2, kind="stable")
    for i in order[:8]:  # the chamfer estimate can be off by a little: verify the top few exactly
        x, y = int(xs[i]), int(ys[i])
        c = exact_clearance(safe, x, y, float(dist[y, x]))
        if c >= min_clearance:
            return LandingChoice(x, y, c)
    return _fallback_exact(safe, min_clearance, dist)


def _within(dist: np.ndarray, allowed: np.ndarray | None) -> np.ndarray:
    """A clearance map with 0 wherever the pixel may not lie (unchanged when `allowed` is None): the
    searches below take only pixels rated > 0 (safe, and allowed), and `_exact_at` only those."""
    return dist if allowed is None else np.where(allowed, dist, np.float32(0.0))


def _precise_within(safe: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """The Euclidean clearance map, 0 wherever `dist` rates the pixel 0 (unsafe or not allowed)."""
    return np.where(dist > 0, _precise_map(safe), np.float32(0.0))


def _nearest_ample(
    safe: np.ndarray,
    dist: np.ndarray,
    ample: float,
    reference: tuple[float, float] | None,
    held: tuple[float, float] | None = None,
    min_clearance: float = 0.0,
    hold_share: float = HOLD_SHARE,
) -> LandingChoice | None:
    """The reference pixel (default: the centre) when its exact clearance is >= `ample`, else the
    `held` pixel when it has `hold_share` of that (and the minimum), else the nearest pixel with
    `AMPLE_MARGIN` * `ample`, else the nearest with `ample`; None when none has it."""
    h, w = safe.shape
    rx, ry = reference if reference is not None else ((w - 1) / 2.0, (h - 1) / 2.0)
    for pixel, need in (((rx, ry), ample), (held, max(min_clearance, hold_share * ample))):
        kept = _exact_at(safe, dist, pixel) if pixel is not None else None
        if kept is not None and kept.clearance >= need:
            return kept
    for need in (ample * AMPLE_MARGIN, ample):
        choice = _nearest_with(safe, dist, need, rx, ry)
        if choice is not None:
            return choice
    return None


def _exact_at(safe: np.ndarray, dist: np.ndarray, pixel: tuple[float, float]) -> LandingChoice | None:
    """`pixel` (rounded) with its exact clearance when it lies in the mask and `dist` rates it > 0
    (safe, and allowed), else None."""
    h, w = safe.shape
    if not all(math.isfinite(c) for c in pixel):
        return None
    x, y = round(pixel[0]), round(pixel[1])
    if not (0 <= x < w and 0 <= y < h and dist[y, x] > 0):
        return None
    return LandingChoice(x, y, exact_clearance(safe, x, y, float(dist[y, x])))


def _nearest_with(
    safe: np.ndarray, dist: np.ndarray, need: float, rx: float, ry: float
) -> LandingChoice | None:
    """The pixel nearest (rx, ry) whose exact clearance is >= `need`, or None.

    Candidates are the pixels the chamfer map rates >= `CHAMFER_FLOOR` * `need` (so none with enough
    room is left out), nearest first, each checked exactly; when the nearest `AMPLE_CANDIDATES` all
    fall short, the exact transform decides.
    """
    ys, xs = np.nonzero(dist >= need * CHAMFER_FLOOR)
    if ys.size == 0:
        return None
    d2 = (xs - rx) ** 2 + (ys - ry) ** 2
    k = min(AMPLE_CANDIDATES, d2.size)
    nearest = np.argpartition(d2, k - 1)[:k] if k < d2.size else np.arange(d2.size)
    choice = _first_with(safe, dist, xs, ys, nearest[np.argsort(d2[nearest], kind="stable")], need)
    if choice is not None or k == d2.size:  # found, or every candidate was checked exactly
        return choice
    precise = _precise_within(safe, dist)
    ys, xs = np.nonzero(precise >= max(need - 1e-3, 1e-3))  # float32 vs exact: rechecked
    order = np.argsort((xs - rx) ** 2 + (ys - ry) ** 2, kind="stable")
    return _first_with(safe, precise, xs, ys, order, need)


def _first_with(
    safe: np.ndarray, dist: np.ndarray, xs: np.ndarray, ys: np.ndarray, order: np.ndarray, need: float
) -> LandingChoice | None:
    """The first candidate (xs[i], ys[i]) in `order` whose exact clearance is >= `need`, or None;
    `dist` is the estimate that starts each exact search."""
    for i in order:
        x, y = int(xs[i]), int(ys[i])
        c = exact_clearance(safe, x, y, float(dist[y, x]))
        if c >= need:
            return LandingChoice(x, y, c)
    return None


def _fallback_exact(
    safe: np.ndarray, min_clearance: float, dist: np.ndarray | None = None
) -> LandingChoice | None:
    """Rare path: the chamfer estimate `dist` overrated every top candidate; use the exact transform
    (on the pixels `dist` rates > 0; every safe pixel when not given)."""
    dist = _precise_map(safe) if dist is None else _precise_within(safe, dist)
    best = float(dist.max())
    if best < min_clearance or best <= 0:
        return None
    h, w = safe.shape
    ys, xs = np.nonzero(dist >= max(best - TIE_PX, min_clearance))  # never below the minimum
    i = int(np.argmin((xs - (w - 1) / 2.0) ** 2 + (ys - (h - 1) / 2.0) ** 2))
    x, y = int(xs[i]), int(ys[i])
    c = exact_clearance(safe, x, y, best)
    return LandingChoice(x, y, c) if c >= min_clearance else None  # float32 transform vs exact: unsafe
