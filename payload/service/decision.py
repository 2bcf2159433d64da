"""The live service's decision policy: one frame's perception result + telemetry -> a target or a reason.

Uncertain means no target: a frame the frame gate rejected, no landing pixel, an E2 window not yet
full, a clearance in metres with no height, or anything `targeting.solve_target` refuses. Each
change of reason is logged once and announced (STATUSTEXT) through the announcer.

A sent target is held on the ground (`perception.hold_target_s`): its ground point (local NED, from
the pose and height at the exposure) is projected into the next frames, and the landing choice keeps
it while it keeps half the ample clearance there, instead of re-choosing a site against every new
view of a moving camera. Without a local position or a height nothing is held.

With `perception.e2_register` (opt-in), the same pose and height give each frame's view of the
ground (`targeting.ground_homography`), which registers the E2 window: an unsafe spot seen in the
last frames stays where it lies on the ground instead of where it lay in the image.

With `perception.commit_height_m` (default 4 m; 0 turns it off), at or below that height (known,
fresh) the site is committed: the held ground point is the only target, kept while its pixel is
seen safe with the minimum clearance and while the last target went out less than
`COMMIT_MAX_AGE_S` ago (not the 2 s of a held target: a pause in the last metres must not end the
commitment, but a point from an earlier flight must not start one); when it is not seen safe,
nothing is sent (the autopilot, below its own lowest tracking height, PLND_ALT_MIN / PLD_FAPPR_ALT,
then lands where it is) instead of choosing a new site in a view a few metres wide. Set it at or
below that autopilot height. Above it, up to `COMMIT_BAND` times it, the held point is kept only
while it has the full ample clearance (not half): the site committed to is one that had all the
room in the last, wider, views.

With `perception.max_divert_m` (default 20 m; 0 turns it off), a landing stays near where it
began: from the first frame after the autopilot's HEARTBEAT says it is landing (ArduCopter LAND,
PX4 AUTO.LAND / AUTO.PRECLAND), only ground within that radius of the vehicle's position then may
be chosen; without a view of the ground, no target. The anchor is dropped when the vehicle leaves
the landing mode.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

from payload.config import Config
from payload.mavlink import messages as mm
from payload.mavlink.announce import Announcer
from payload.mavlink.telemetry import Telemetry
from payload.perception import landing
from payload.perception.pipeline import Reach
from payload.service import targeting
from payload.service.targeting import Target, intrinsics_for, nadir_pixel, solve_target

log = logging.getLogger("payload.service")

HEIGHT_MAX_AGE_NS = 1_000_000_000
COMMIT_MAX_AGE_S = 30.0  # a committed point is kept while the last target went out at most this long ago
COMMIT_BAND = 2.0  # up to this times the commit height, a held point needs the full ample clearance
MODE_MAX_AGE_NS = 3_000_000_000  # a HEARTBEAT (1 Hz) older than this says nothing about the mode now


@dataclass(frozen=True)
class Outgoing:
    """A target ready to send, with the capture time of its frame."""

    frame_index: int
    t_ns: int
    target: Target


class DecisionPolicy:
    """Turns `Perception.decide` output into an `Outgoing` target or None (state: last reason)."""

    def __init__(self, cfg: Config, telemetry: Telemetry, announcer: Announcer) -> None:
        self.cfg = cfg
        self.telemetry = telemetry
        self.announcer = announcer
        self.no_target_reason = ""
        self.square_safe: bool | None = None  # the last frame's verdict on the central square
        self.gate_reason = ""  # why the frame gate rejected the last frame ("" when it passed)
        self._intrinsics: dict[tuple[int, int], Any] = {}
        self._held: tuple[float, float, float] | None = None  # the last sent target's ground point, NED
        self._held_ns = 0  # capture time of its frame
        self._anchor: tuple[float, float] | None = None  # where the landing began (north, east)

    def intrinsics_for(self, shape: tuple[int, ...]) -> Any:
        """Intrinsics for a source frame shape (config values scaled to the frames received; cached)."""
        key = (int(shape[1]), int(shape[0]))
        intr = self._intrinsics.get(key)
        if intr is None:
            from payload import geometry

            cam = self.cfg.camera
            base = intrinsics_for(cam, cam.width or key[0], cam.height or key[1])
            intr = base if (base.width, base.height) == key else geometry.scale_intrinsics(base, *key)
            self._intrinsics[key] = intr
        return intr

    def decide(self, frame: Any, result: Any, perception: Any, now_ns: int) -> Outgoing | None:
        """The target for one processed frame (`frame.image`, `frame.t_ns`), or None with a reason."""
        intr = self.intrinsics_for(frame.image.shape)
        m = self.cfg.perception.min_clearance_m
        height = self.telemetry.height_m(now_ns, HEIGHT_MAX_AGE_NS)
        min_clear = clearance_px_at(m, height, intr.fx)
        ample = clearance_px_at(self.cfg.perception.ample_clearance_m, height, intr.fx)  # None: configured px
        pc = self.cfg.perception
        anchor = self._landing_anchor(now_ns)
        register = pc.e2 and pc.e2_register
        pose = None  # the camera's pose at the exposure, for the held target, E2 and the divert limit
        ch = pc.commit_height_m if height is not None else 0.0  # 0: no commit height, or no height
        committing = ch > 0 and height <= ch
        nearing = ch > 0 and ch < height <= COMMIT_BAND * ch  # just above it: commit only to a roomy site
        if pc.hold_target_s > 0 or register or anchor is not None or committing:
            pose = targeting.camera_pose(self.cfg.camera, self.telemetry, frame.t_ns, self.cfg.limits)
        view = None
        if pose is not None and (register or anchor is not None):
            view = targeting.ground_homography(intr, pose, height)
        reach = None if anchor is None else Reach(view, anchor, pc.max_divert_m)
        committed = committing and pose is not None and self._held_age_ok(frame.t_ns, COMMIT_MAX_AGE_S)
        decision = perception.decide(
            result,
            frame.t_ns / 1e9,
            frame.image.shape,
            min_clear,
            ample_clearance_px=ample,
            reference_px=nadir_pixel(intr, self.cfg.camera, self.telemetry, frame.t_ns, self.cfg.limits),
            held_px=self._held_pixel(intr, frame.t_ns, pose, committed),
            ground_view=view if register else None,
            reach=reach,
            frame=frame.image,
            commit=committed,
            hold_share=1.0 if nearing else landing.HOLD_SHARE,
        )
        self.square_safe = bool(decision.square_safe)
        self.gate_reason = decision.gate_reason
        self._announce_gate(decision.gate_reason)
        reason = ""
        target = None
        if decision.gate_reason:
            reason = f"frame rejected: {decision.gate_reason}"
        elif reach is not None and view is None:
            reason = "divert limit set but no view of the ground (pose or height unknown)"
        elif decision.landing_px is None and committed:
            reason = "the committed site is not seen safe (below the commit height)"
        elif decision.landing_px is None:
            reason = "no pixel is safe enough" + ("" if reach is None else " within the divert limit")
        elif not perception.history_full:
            reason = "E2 history not yet full"  # too few frames to trust that a hazard is not flickering
        elif m > 0 and height is None:
            reason = "min_clearance_m set but no height known"
        else:
            target, reason = solve_target(
                decision.landing_px,
                intr,
                self.cfg.camera,
                self.cfg.mavlink,
                self.telemetry,
                frame.t_ns,
                now_ns,
                self.cfg.limits,
            )
        if target is None:
            no_pixel = decision.landing_px is None and not decision.gate_reason and not committed
            self._no_target(reason, no_pixel)
            return None
        if committed:  # the point stays the one chosen higher up (no drift by re-projection)
            self._held_ns = frame.t_ns
        else:
            self._hold(decision.landing_px, intr, frame.t_ns, height, pose)
        self.no_target_reason = ""
        self.announcer.update("site", "ok", mm.SEVERITY["info"], "landing site found")
        return Outgoing(frame.index, frame.t_ns, target)

    def _landing_anchor(self, now_ns: int) -> tuple[float, float] | None:
        """Where the current landing began (the vehicle's north, east), or None: no divert limit, not
        landing, or no position yet. Set at the first frame of a landing, dropped when it ends."""
        if self.cfg.perception.max_divert_m <= 0 or not self.telemetry.landing(now_ns, MODE_MAX_AGE_NS):
            self._anchor = None
            return None
        if self._anchor is None:
            pos = self.telemetry.fresh_position(now_ns, HEIGHT_MAX_AGE_NS)
            if pos is not None:
                self._anchor = (pos.north, pos.east)
                log.info(
                    "decision: landing began at N %.1f E %.1f m (divert limit %.0f m)",
                    pos.north,
                    pos.east,
                    self.cfg.perception.max_divert_m,
                )
        return self._anchor

    def _held_age_ok(self, t_ns: int, max_age_s: float) -> bool:
        """A ground point is held and the last target went out at most `max_age_s` before `t_ns`."""
        return self._held is not None and max_age_s > 0 and 0 <= t_ns - self._held_ns <= max_age_s * 1e9

    def _held_pixel(
        self, intr: Any, t_ns: int, pose: Any, committed: bool = False
    ) -> tuple[float, float] | None:
        """Where the held ground point lies in the frame captured at `t_ns` from `pose` (None: none
        held, older than `hold_target_s` (`COMMIT_MAX_AGE_S` when committed), or no pose)."""
        max_age_s = COMMIT_MAX_AGE_S if committed else self.cfg.perception.hold_target_s
        if pose is None or not self._held_age_ok(t_ns, max_age_s):
            return None
        return targeting.pixel_of_ground_point(self._held, intr, pose)

    def _hold(
        self, pixel: tuple[float, float], intr: Any, t_ns: int, height: float | None, pose: Any
    ) -> None:
        """Remember the ground point of the pixel just sent (nothing when it cannot be placed)."""
        self._held = targeting.ground_point(pixel, intr, pose, height) if pose is not None else None
        self._held_ns = t_ns

    def _announce_gate(self, reason: str) -> None:
        """STATUSTEXT once per change of the gate's state (nothing at start while frames pass)."""
        if reason:
            self.announcer.update("frame", reason, mm.SEVERITY["warning"], f"frame rejected: {reason}")
        elif self.announcer.state("frame") not in (None, "ok"):
            self.announcer.update("frame", "ok", mm.SEVERITY["info"], "frames ok again")

    def _no_target(self, reason: str, no_pixel: bool) -> None:
        if reason != self.no_target_reason:
            log.info("decision: no target: %s", reason)
        self.no_target_reason = reason
        if no_pixel:
            self.announcer.update("site", "none", mm.SEVERITY["warning"], "no safe landing site")
        elif reason.startswith(("E2 history", "frame rejected")):
            pass  # warm-up is not worth a WARNING; a rejected frame is announced by its own key
        else:
            self.announcer.update("site", f"blocked:{reason}", mm.SEVERITY["warning"], f"no target: {reason}")


def clearance_px_at(metres: float, height: float | None, fx: float) -> float | None:
    """A clearance configured in metres as source pixels at `height`; None when off (<= 0) or no height."""
    if metres <= 0 or height is None:
        return None
    from payload.perception.landing import clearance_px_from_metres

    return clearance_px_from_metres(metres, height, fx)
