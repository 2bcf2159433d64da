"""Draw a FrameDecision onto its source frame: what `payload replay --out` writes.

Red tint: confidently dangerous pixels; orange: the other unsafe pixels after E1/E2 (uncertain, or
added by E1/E2); both mapped back onto the source crop. Grey lines: the crop the model
sees. The central square: white when the frame judges the site safe, black when not. Top left: the
running safety prediction and the video verdict so far, the square's safe fraction and the FPS.
Green cross and circle: the landing pixel and its clearance. A frame the frame gate rejected says
so and why, in place of the landing line.
"""

from __future__ import annotations

import cv2
import numpy as np

from payload.perception.pipeline import FrameDecision
from payload.perception.verdict import video_verdict

RED = (0, 0, 255)
ORANGE = (0, 165, 255)
WHITE = (255, 255, 255)
BLACK = (0, 0, 0)
GREEN = (0, 255, 0)
GREY = (128, 128, 128)


def annotate(frame: np.ndarray, decision: FrameDecision, fps: float | None = None) -> np.ndarray:
    """A new BGR image: `frame` with the decision drawn on it."""
    if frame.ndim == 2 or frame.shape[2] == 1:
        out = cv2.cvtColor(frame.reshape(frame.shape[:2]), cv2.COLOR_GRAY2BGR)
    else:
        out = frame[:, :, :3].copy()  # BGR, or BGRA without its alpha
    geo = decision.geometry
    if geo is not None:
        crop = out[geo.y0 : geo.y0 + geo.crop_h, geo.x0 : geo.x0 + geo.crop_w]
        size = (geo.crop_w, geo.crop_h)
        unsafe = decision.unsafe_mask
        colours = np.empty((*unsafe.shape, 3), np.uint8)
        colours[:] = ORANGE  # unsafe but not confidently dangerous: uncertain, or added by E1/E2
        if decision.danger_mask is not None and decision.danger_mask.shape == unsafe.shape:
            colours[decision.danger_mask] = RED
        mask = cv2.resize(unsafe.view(np.uint8), size, interpolation=cv2.INTER_NEAREST)
        tint = cv2.resize(colours, size, interpolation=cv2.INTER_NEAREST)
        tinted = cv2.addWeighted(crop, 0.55, tint, 0.45, 0.0)
        cv2.copyTo(tinted, mask, crop)
        cv2.rectangle(out, (geo.x0, geo.y0), (geo.x0 + geo.crop_w - 1, geo.y0 + geo.crop_h - 1), GREY, 1)
    scale = max(out.shape[0], out.shape[1]) / 1000.0
    thick = max(1, round(2 * scale))
    u0, v0, u1, v1 = decision.square_box
    colour = WHITE if decision.square_safe else BLACK
    cv2.rectangle(out, (round(u0), round(v0)), (round(u1), round(v1)), colour, max(2, 2 * thick))
    if decision.landing_px is not None:
        u, v = round(decision.landing_px[0]), round(decision.landing_px[1])
        cv2.drawMarker(out, (u, v), GREEN, cv2.MARKER_CROSS, max(10, round(30 * scale)), thick)
        if decision.clearance_px:
            cv2.circle(out, (u, v), max(1, round(decision.clearance_px)), GREEN, thick)
    verdict = "SAFE" if video_verdict(decision.safety_prediction) else "UNSAFE"
    lines = [
        f"safety prediction {decision.safety_prediction:.2f} {verdict}",
        f"square {100 * decision.safe_fraction:.0f}% safe",
    ]
    if decision.landing_px is not None and decision.clearance_px is not None:
        lines.append(
            f"landing ({decision.landing_px[0]:.0f}, {decision.landing_px[1]:.0f}) "
            f"clearance {decision.clearance_px:.0f} px"
        )
    elif decision.gate_reason:
        lines.append(f"FRAME REJECTED: {decision.gate_reason}")
    else:
        lines.append("landing: none safe enough")
    if fps is not None:
        lines.append(f"{fps:.1f} fps")
    font_scale = 0.6 * max(scale, 0.4)
    step = round(28 * max(scale, 0.4))
    for i, text in enumerate(lines):
        org = (10, step * (i + 1))
        cv2.putText(out, text, org, cv2.FONT_HERSHEY_SIMPLEX, font_scale, BLACK, thick + 2, cv2.LINE_AA)
        cv2.putText(out, text, org, cv2.FONT_HERSHEY_SIMPLEX, font_scale, WHITE, thick, cv2.LINE_AA)
    return out
