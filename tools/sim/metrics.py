"""Pure numbers of one landing and of many: touchdown safety and clearance from the label map, the
LANDING_TARGET stream as the autopilot received it (rate, gaps, age), PrecLand messages, the chosen
landing point (where the final targets pointed) and the error to it."""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence

import numpy as np

from .scene import SimScene

LOST = ("target lost",)  # ArduPilot "PrecLand: Target Lost"
PRECLAND_WORDS = ("precland", "plnd", "precision land", "landing target")
FINAL_WINDOW_S = 3.0  # the chosen point: median of where the targets of the last seconds pointed


def _is_lost(text: str) -> bool:
    low = text.lower()
    return any(w in low for w in LOST)


def stream_stats(times: Sequence[float], ages_ms: Sequence[float]) -> dict:
    """Rate, gaps and ages of a target stream (arrival times in s, ages in ms)."""
    if not times:
        return {
            "count": 0,
            "rate_hz": 0.0,
            "max_gap_s": None,
            "gaps_over_0_5s": 0,
            "age_ms_p50": None,
            "age_ms_max": None,
        }
    t = np.asarray(times, dtype=float)
    gaps = np.diff(t) if len(t) > 1 else np.zeros(0)
    span = t[-1] - t[0]
    return {
        "count": len(t),
        "rate_hz": round(float((len(t) - 1) / span), 2) if span > 0 else 0.0,
        "max_gap_s": round(float(gaps.max()), 3) if len(gaps) else None,
        "gaps_over_0_5s": int((gaps > 0.5).sum()),
        "age_ms_p50": round(float(np.median(ages_ms)), 1),
        "age_ms_max": round(float(np.max(ages_ms)), 1),
    }


def _round(x: float | None, nd: int = 2) -> float | None:
    return None if x is None else round(x, nd)


def landing_metrics(
    *,
    scene: SimScene,
    touchdown: tuple[float, float],
    t_land: float,
    t_down: float,
    targets: Sequence,
    texts: Sequence,
    ground_of: Callable[[object], tuple[float, float] | None],
    height_at: Callable[[float], float | None] = lambda t: None,
) -> dict:
    """The report fields of one landing (see docs/sim.md)."""
    safe, clearance = scene.lookup(*touchdown)
    descent = [r for r in targets if t_land <= r.t <= t_down]
    final = [r for r in descent if r.t >= t_down - FINAL_WINDOW_S] or descent[-5:]
    pts = [p for p in (ground_of(r) for r in final) if p is not None]
    chosen = (float(np.median([p[0] for p in pts])), float(np.median([p[1] for p in pts]))) if pts else None
    all_pts = [
        (round(p[0], 2), round(p[1], 2)) for p in (ground_of(r) for r in targets[::3]) if p is not None
    ]
    lost_descent = [x for x in texts if _is_lost(x.text) and t_land <= x.t <= t_down]
    gaps = [
        {"t_s": round(a.t - t_land, 2), "gap_s": round(b.t - a.t, 3), "height_m": _round(height_at(a.t))}
        for a, b in itertools.pairwise(descent)
        if b.t - a.t > 0.5
    ]
    out = {
        "touchdown_ne": [round(touchdown[0], 3), round(touchdown[1], 3)],
        "touchdown_safe": safe,
        "clearance_m": round(clearance, 3),
        "time_to_land_s": round(t_down - t_land, 1),
        "target_lost_count": len(lost_descent),
        "target_lost_count_flight": sum(1 for x in texts if _is_lost(x.text)),
        "precland_texts": [x.text for x in texts if any(w in x.text.lower() for w in PRECLAND_WORDS)],
        "targets_descent": stream_stats([r.t for r in descent], [r.age_ms for r in descent]),
        "targets_flight": stream_stats([r.t for r in targets], [r.age_ms for r in targets]),
        "gaps_descent": gaps,
        "chosen_point_ne": [round(chosen[0], 3), round(chosen[1], 3)] if chosen else None,
        "horizontal_error_m": round(math.hypot(touchdown[0] - chosen[0], touchdown[1] - chosen[1]), 3)
        if chosen
        else None,
        "chosen_point_safe": scene.lookup(*chosen)[0] if chosen else None,
        "target_points": all_pts,
    }
    return out


def _max_gap(landings: Sequence[dict]) -> float | None:
    gaps = [r["targets_descent"]["max_gap_s"] for r in landings if r.get("targets_descent")]
    gaps = [g for g in gaps if g is not None]
    return max(gaps) if gaps else None


MAX_TARGET_AGE_MS = 450.0  # payload's mavlink.max_target_age_ms in the harness (the CPU model is slow)


def starved(rec: dict, max_age_ms: float = MAX_TARGET_AGE_MS) -> bool:
    """A payload landing whose model took longer a frame (median) than a target may be old: payload
    rightly sent (almost) nothing, so the landing measured the machine's load, not payload."""
    ms = rec.get("payload_inference_ms")
    return bool(rec.get("payload")) and ms is not None and ms >= max_age_ms


def aggregate(landings: Sequence[dict]) -> dict:
    """Per (autopilot, payload) group: landings flown, failures, safe touchdowns, medians; for payload
    groups also the landings `starved` of CPU and the safe rate of the others."""
    groups: dict[str, list[dict]] = {}
    for rec in landings:
        groups.setdefault(f"{rec['autopilot']}/{'payload' if rec['payload'] else 'control'}", []).append(rec)
    out = {}
    for key, recs in sorted(groups.items()):
        ok = [r for r in recs if "error" not in r]
        safe = [r for r in ok if r.get("touchdown_safe")]

        def med(field: str, rs: list[dict] = ok) -> float | None:
            vals = [r[field] for r in rs if r.get(field) is not None]
            return round(float(np.median(vals)), 3) if vals else None

        out[key] = {
            "flown": len(recs),
            "errors": len(recs) - len(ok),
            "touchdown_safe": len(safe),
            "safe_rate": round(len(safe) / len(ok), 3) if ok else None,
            "clearance_m_median": med("clearance_m"),
            "horizontal_error_m_median": med("horizontal_error_m"),
            "time_to_land_s_median": med("time_to_land_s"),
            "target_lost_descent_total": sum(r.get("target_lost_count", 0) for r in ok),
            "max_gap_s_descent_max": _max_gap(ok),
            "payload_targets_sent_median": med("payload_targets_sent"),
            "payload_inference_ms_median": med("payload_inference_ms"),
        }
        if any(r.get("payload") for r in recs):
            fed = [r for r in ok if not starved(r)]
            out[key]["starved"] = len(ok) - len(fed)
            out[key]["safe_rate_fed"] = (
                round(sum(1 for r in fed if r.get("touchdown_safe")) / len(fed), 3) if fed else None
            )
    return out
