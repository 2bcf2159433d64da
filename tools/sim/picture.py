"""Top-down picture of a landing: the scene (unsafe ground tinted red), the track (blue), where the
LANDING_TARGETs pointed (yellow), the chosen point (cyan ring), the start (white) and the touchdown
(green cross when safe, red when not)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from .scene import SimScene


def draw(
    scene: SimScene, landing: dict, path: Path, *, margin_m: float = 12.0, px_per_m: float = 16.0
) -> None:
    pts = [tuple(landing.get("start_ne", (0.0, 0.0)))]
    pts += [tuple(p[:2]) for p in landing.get("track", [])]
    if landing.get("touchdown_ne"):
        pts.append(tuple(landing["touchdown_ne"]))
    n = np.array([p[0] for p in pts])
    e = np.array([p[1] for p in pts])
    n0, n1 = n.min() - margin_m, n.max() + margin_m
    e0, e1 = e.min() - margin_m, e.max() + margin_m
    c0, r0 = scene.to_pixel(np.array(n1), np.array(e0))
    c1, r1 = scene.to_pixel(np.array(n0), np.array(e1))
    h, w = scene.safe.shape
    r0, r1 = int(max(0, np.floor(r0))), int(min(h, np.ceil(r1)))
    c0, c1 = int(max(0, np.floor(c0))), int(min(w, np.ceil(c1)))
    img = scene.image[r0:r1, c0:c1].astype(np.float32)
    unsafe = ~scene.safe[r0:r1, c0:c1]
    img[unsafe] = img[unsafe] * 0.6 + np.array([0, 0, 255], np.float32) * 0.4
    scale = px_per_m * scene.res_m
    img = cv2.resize(img.astype(np.uint8), None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)

    def px(north: float, east: float) -> tuple[int, int]:
        c, r = scene.to_pixel(np.array(north), np.array(east))
        return round((float(c) - c0 + 0.5) * scale), round((float(r) - r0 + 0.5) * scale)

    for p in landing.get("target_points", []):
        cv2.circle(img, px(*p), 2, (0, 230, 255), -1)
    track = [px(p[0], p[1]) for p in landing.get("track", [])]
    if len(track) > 1:
        cv2.polylines(img, [np.array(track, np.int32)], False, (255, 120, 0), 2)
    cv2.circle(img, px(*landing.get("start_ne", (0.0, 0.0))), 6, (255, 255, 255), 2)
    if landing.get("chosen_point_ne"):
        cv2.circle(img, px(*landing["chosen_point_ne"]), 9, (255, 255, 0), 2)
    if landing.get("touchdown_ne"):
        colour = (0, 220, 0) if landing.get("touchdown_safe") else (0, 0, 255)
        cv2.drawMarker(img, px(*landing["touchdown_ne"]), colour, cv2.MARKER_CROSS, 22, 3)
    label = (
        f"{landing['autopilot']} seed {landing['seed']} {'payload' if landing['payload'] else 'control'}: "
        f"{'SAFE' if landing.get('touchdown_safe') else 'UNSAFE'} clearance "
        f"{landing.get('clearance_m', 0):.2f} m"
    )
    (tw, th), _ = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, 0.55, 1)
    cv2.rectangle(img, (4, 4), (12 + tw, 12 + th), (0, 0, 0), -1)
    cv2.putText(img, label, (8, 8 + th), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 1, cv2.LINE_AA)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), img)
