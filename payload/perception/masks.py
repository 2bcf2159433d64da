"""Thresholds: P(safe)/P(danger) planes -> boolean masks.

A pixel is *safe* when P(safe) >= θs and P(danger) < θd; it is *danger* when P(danger) >= θd;
anything else (neither confident, e.g. with θs + θd > 1) is *uncertain*. Only safe pixels are
safe: `unsafe = ~safe` covers danger and uncertain alike. When both tests pass the pixel is danger
(a conflict is not confidence).
"""

from __future__ import annotations

import numpy as np

from payload.config import check_threshold


def resolve_thresholds(
    theta_safe: float, theta_danger: float, default_safe: float = 0.5
) -> tuple[float, float]:
    """(θs, θd): a negative θs takes `default_safe` (from model metadata), a negative θd is 1 - θs."""
    ts = default_safe if theta_safe < 0 else theta_safe
    td = 1.0 - ts if theta_danger < 0 else theta_danger
    return check_threshold(ts, "theta_safe"), check_threshold(td, "theta_danger")


def safe_mask(p_safe: np.ndarray, p_danger: np.ndarray, theta_safe: float, theta_danger: float) -> np.ndarray:
    """True where the pixel is confidently safe and not dangerous."""
    return (p_safe >= theta_safe) & (p_danger < theta_danger)


def danger_mask(p_danger: np.ndarray, theta_danger: float) -> np.ndarray:
    """True where the pixel is confidently dangerous."""
    return p_danger >= theta_danger


def unsafe_mask(
    p_safe: np.ndarray, p_danger: np.ndarray, theta_safe: float, theta_danger: float
) -> np.ndarray:
    """True where the pixel is not confidently safe (danger or uncertain)."""
    return ~safe_mask(p_safe, p_danger, theta_safe, theta_danger)
