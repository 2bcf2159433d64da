"""Training pairs and validation flights from labelled real imagery (`ortho.OrthoScene`).

Training: random cameras aimed at safe and unsafe ground in equal shares (class balance), at a
ground resolution drawn log-uniformly between what the imagery supports (at most `max_upsample`
times finer than the image) and `max_gsd_m`, looking up to `max_deflection_deg` off nadir; views
that see more than `max_void` outside the imagery are drawn again. Each image gets random
colour-to-grey weights and the camera effects of `augment.CameraEffects`.

Validation: the paper's protocol for each labelled site of a validation image: a 10 s flight holding
the site at the frame centre, tilt 45-90 degrees, at distances where the camera's ground resolution
is no finer than the image's divided by `max_upsample` (the imagery's resolution is respected).
"""

from __future__ import annotations

import csv
import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np

from tools.model.samples import DEFAULT_UNSAFE

from .augment import CameraEffects, camera_image, to_png, to_uint8
from .camera import Camera, CameraOptions, camera_from_target, intrinsics
from .dataset import _write_index, assign_splits, contact_sheet
from .ortho import OrthoLabels, OrthoScene, matching_regions, names_any
from .progress import progress
from .videos import FlightOptions, Site, _writer, flight_cameras


@dataclass(frozen=True)
class OrthoBuildOptions:
    """How training pairs are drawn from real imagery."""

    count: int = 1000
    seed: int = 0
    size: int = 512
    hfov_deg: float = 65.0
    max_upsample: float = 2.0  # camera pixels at most this much finer than the image's
    max_gsd_m: float = 0.3  # coarsest ground resolution drawn, m/px
    max_deflection_deg: float = 40.0
    safe_aim_share: float = 0.5  # aim at a safe pixel this often (else at an unsafe one)
    aim_words: tuple[str, ...] = ()  # aim at unsafe regions whose reason names one of these ...
    aim_words_share: float = 0.5  # ... this often (the rest as `safe_aim_share` says)
    max_void: float = 0.02  # views seeing more than this no-data are redrawn
    max_mirrored: float = 0.15  # views seeing more than this beyond the image's edges are redrawn
    test_fraction: float = 0.1
    representative_fraction: float = 0.03
    mark_default: bool = False  # write DEFAULT_UNSAFE where the unsafe label is the file's default
    effects: CameraEffects = field(default_factory=CameraEffects)
    colour: bool = False  # RGB images (random white balance and saturation) instead of grey


def _aim(scene: OrthoScene, rng: np.random.Generator, pool: np.ndarray) -> np.ndarray | None:
    """A world point in `pool` (a bool raster of the image), or None when it has no pixel."""
    rows, cols = np.nonzero(pool[::4, ::4])
    if len(rows) == 0:
        return None
    k = rng.integers(len(rows))
    cr = np.array([[cols[k] * 4 + rng.uniform(0, 4), rows[k] * 4 + rng.uniform(0, 4)]])
    return scene.pixel_to_world(cr)[0]


def focus_pool(scene: OrthoScene, opts: OrthoBuildOptions) -> np.ndarray | None:
    """The seen pixels of the regions `opts.aim_words` names, or None when no words are given or
    those regions lie in no-data (then the aims are the plain ones)."""
    if not opts.aim_words:
        return None
    pool = matching_regions(scene.labels.regions, scene.shape, opts.aim_words) & scene.unsafe
    return pool if pool.any() else None


def sample_view(
    scene: OrthoScene, rng: np.random.Generator, opts: OrthoBuildOptions, focus: np.ndarray | None = None
) -> tuple[Camera, dict]:
    """A camera over `scene` per `opts` (the least mirrored one tried where none is within
    `max_mirrored`), aimed into `focus` (`focus_pool`) `opts.aim_words_share` of the time; raises
    ValueError when every view sees too much no-data."""
    fx = intrinsics(opts.size, opts.size, opts.hfov_deg)[0]
    lo = max(scene.gsd / opts.max_upsample, 0.01)
    extent_m = min(scene.shape) * scene.gsd  # a view much wider than the image would be mostly mirror
    hi = max(min(opts.max_gsd_m, 1.2 * extent_m / opts.size), lo * 1.5)
    cam_opts = CameraOptions(width=opts.size, height=opts.size, hfov_deg=opts.hfov_deg)
    best: tuple[float, Camera, dict] | None = None
    for _ in range(60):
        want_safe = bool(rng.random() < opts.safe_aim_share)
        focused = focus is not None and bool(rng.random() < opts.aim_words_share)
        pools = (
            [focus] if focused else [scene.safe, scene.unsafe] if want_safe else [scene.unsafe, scene.safe]
        )
        xy = _aim(scene, rng, pools[0])
        if xy is None and len(pools) > 1:
            xy = _aim(scene, rng, pools[1])
        gsd = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
        deflection = float(rng.uniform(0.0, np.radians(opts.max_deflection_deg)))
        height = gsd * fx * np.cos(deflection) ** 1.5
        azimuth, roll = rng.uniform(0.0, 2 * np.pi, 2)
        cam = camera_from_target(np.array([xy[0], xy[1], 0.0]), height, deflection, azimuth, roll, cam_opts)
        view = scene.render(cam)
        void, mirrored = 1.0 - float(view.hit.mean()), scene.last_mirrored
        meta = {
            "target_x": float(xy[0]),
            "target_y": float(xy[1]),
            "height_m": float(height),
            "gsd_m": gsd,
            "deflection_deg": float(np.degrees(deflection)),
            "aim": "focus" if focused else "safe" if want_safe else "unsafe",
            "mirrored": round(mirrored, 3),
        }
        if void <= opts.max_void and mirrored <= opts.max_mirrored:
            return cam, meta
        if void <= opts.max_void and (best is None or mirrored < best[0]):
            best = (mirrored, cam, meta)
    if best is not None:  # a small image: the least mirrored of the views tried
        return best[1], best[2]
    raise ValueError(
        f"{scene.source}: no camera view avoids the no-data areas (image too small for the range)"
    )


def render_ortho_pair(
    scene: OrthoScene, rng: np.random.Generator, opts: OrthoBuildOptions, focus: np.ndarray | None = None
) -> tuple:
    """(8-bit gray image, 0/255 mask, index record) for one random view (`sample_view`)."""
    cam, meta = sample_view(scene, rng, opts, focus)
    view = scene.render(cam)
    image = camera_image(view.color, rng, opts.effects, colour=opts.colour)
    mask = view.mask()
    record = {"source": scene.source, **cam.as_record(), **meta, "safe_fraction": float((mask > 0).mean())}
    if opts.mark_default:
        mask = mark_default(mask, view.hit, scene.drawn_view(cam))
        record["default_fraction"] = float((mask == DEFAULT_UNSAFE).mean())
    return to_png(image), mask, record


def mark_default(mask: np.ndarray, hit: np.ndarray, drawn: np.ndarray) -> np.ndarray:
    """`mask` (0/255) with `DEFAULT_UNSAFE` on the unsafe pixels that see imagery no polygon covers:
    still unsafe by the (127, 255] rule, but known to be the label file's default rather than a
    labeller's decision, so training can trust it less (`tools.model train --default-weight`)."""
    return np.where((mask == 0) & hit & ~drawn, DEFAULT_UNSAFE, mask).astype(np.uint8)


def _render_with_retries(
    scene: OrthoScene, opts: OrthoBuildOptions, i: int, focus: np.ndarray | None = None, tries: int = 5
) -> tuple:
    """Pair `i`, drawn again with a fresh sub-seed when a draw finds no usable view (a small image's
    unlucky aims), so one bad draw never stops a long build; the last failure is raised."""

    def rng(attempt: int) -> np.random.Generator:  # the first draw keeps the original seed
        return np.random.default_rng([opts.seed, i, 7] + ([attempt] if attempt else []))

    for attempt in range(tries - 1):
        try:
            return render_ortho_pair(scene, rng(attempt), opts, focus)
        except ValueError:
            continue
    return render_ortho_pair(scene, rng(tries - 1), opts, focus)


def build_ortho(
    out: Path, scenes: list[OrthoLabels], opts: OrthoBuildOptions, command: str = ""
) -> list[dict]:
    """Render `opts.count` pairs, shared evenly over `scenes`, into `out` (the `build` layout)."""
    if opts.aim_words:
        for labels in scenes:
            if not any(names_any(r, opts.aim_words) for r in labels.regions):
                words = ", ".join(opts.aim_words)
                why = f"no unsafe region's reason names any of: {words} (leave it out)"
                raise ValueError(f"{labels.path}: {why}")
    out = Path(out)
    (out / "images").mkdir(parents=True, exist_ok=True)
    (out / "masks").mkdir(parents=True, exist_ok=True)
    splits = assign_splits(opts.count, opts.seed, opts.test_fraction, opts.representative_fraction)
    rows: list[dict] = []
    sheet = []
    index = 0
    for k, labels in enumerate(scenes):
        n = (opts.count - index) // (len(scenes) - k)
        scene = OrthoScene(labels)
        focus = focus_pool(scene, opts)
        for i in progress(range(index, index + n), f"render {scene.source}", n):
            image, mask, record = _render_with_retries(scene, opts, i, focus)
            name = f"{i:06d}.png"
            cv2.imwrite(str(out / "images" / name), image)
            cv2.imwrite(str(out / "masks" / name), mask)
            rows.append(
                {
                    "id": i,
                    "split": splits[i],
                    "image": f"images/{name}",
                    "mask": f"masks/{name}",
                    **record,
                    "seed": opts.seed,
                }
            )
            if len(sheet) < 8 and i % max(1, n // 2) == 0:
                sheet.append((image, mask))
        index += n
    _write_index(out, rows)
    meta = {
        "count": len(rows),
        "splits": {s: sum(r["split"] == s for r in rows) for s in ("train", "test", "representative")},
        "sources": sorted({r["source"] for r in rows}),
        "label_files": [str(s.path) for s in scenes],
        "mask_values": {"safe": 255, "unsafe": 0},
        "image": "8-bit RGB PNG" if opts.colour else "8-bit gray PNG",
        "channels": 3 if opts.colour else 1,
        "options": asdict(opts),
        "command": command,
    }
    (out / "dataset.json").write_text(json.dumps(meta, indent=2, default=str) + "\n")
    if sheet:
        cv2.imwrite(str(out / "contact_sheet.png"), contact_sheet(sheet))
    return rows


@dataclass(frozen=True)
class ValidationOptions:
    """The real-imagery validation flights."""

    flight: FlightOptions = field(default_factory=lambda: FlightOptions(seconds=10.0, fps=10.0))
    max_upsample: float = 1.5
    distance_span: float = 1.8  # farthest / nearest camera distance
    site_radius_m: float = 4.0
    seed: int = 0


def site_distances(gsd_m: float, fx: float, opts: ValidationOptions) -> tuple[float, float]:
    """(nearest, farthest) camera distance that keeps the camera no finer than gsd / max_upsample."""
    near = max(5.0, gsd_m * fx / opts.max_upsample)
    return near, near * opts.distance_span


def render_validation(
    out: Path, scenes: list[OrthoLabels], opts: ValidationOptions, command: str = ""
) -> Path:
    """One MP4 per labelled site of the validation images, `manifest.csv` (video,label,square) and
    `sites.csv` (scene, site, pixel position, truth, hard case, reason, distances, label check)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows, site_rows = [], []
    todo = [(lab, s) for lab in scenes for s in lab.sites]
    if not todo:
        raise ValueError("no validation sites in the label files")
    cache: dict[str, OrthoScene] = {}
    fx = intrinsics(opts.flight.width, opts.flight.height, opts.flight.hfov_deg)[0]
    for k, (lab, s) in enumerate(progress(todo, "validation flights", total=len(todo))):
        scene = cache.setdefault(lab.scene, OrthoScene(lab))
        near, far = site_distances(lab.gsd_m, fx, opts)
        flight = replace(opts.flight, min_distance_m=near, max_distance_m=far)
        xy = scene.pixel_to_world(np.array([[s.x, s.y]]))[0]
        site = Site(
            f"{lab.scene}-{s.name}", float(xy[0]), float(xy[1]), 0.0, s.truth, opts.site_radius_m, 0.0, ""
        )
        cams = _best_flight(scene, site, flight, np.random.default_rng([opts.seed, 9, k]))
        name = f"{site.name}.mp4"
        writer = _writer(out / name, flight)
        seen, mirrored = [], []
        for cam in cams:
            view = scene.render(cam)
            seen.append(float(view.hit.mean()))
            mirrored.append(scene.last_mirrored)
            img = cv2.cvtColor(to_uint8(view.color), cv2.COLOR_RGB2BGR)
            writer.write(cv2.GaussianBlur(img, (0, 0), flight.blur_px) if flight.blur_px > 0 else img)
        writer.release()
        dist = max(float(np.linalg.norm(c.position - [site.x, site.y, 0.0])) for c in cams)
        square = max(4, int(2 * site.radius * fx / dist))
        disc = _disc_safe_fraction(scene, s.x, s.y, opts.site_radius_m / lab.gsd_m)
        rows.append({"video": name, "label": s.truth, "square": square})
        site_rows.append(
            {
                "scene": lab.scene,
                "site": s.name,
                "video": name,
                "x_px": s.x,
                "y_px": s.y,
                "truth": s.truth,
                "case": s.case,
                "why": s.why,
                "gsd_m": lab.gsd_m,
                "near_m": round(near, 1),
                "far_m": round(far, 1),
                "label_disc_safe": round(disc, 3),
                "min_seen": round(min(seen), 3),
                "mirrored_share": round(float(np.mean(mirrored)), 3),
            }
        )
    with open(out / "manifest.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=["video", "label", "square"])
        w.writeheader()
        w.writerows(rows)
    with open(out / "sites.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(site_rows[0]))
        w.writeheader()
        w.writerows(site_rows)
    (out / "validation.json").write_text(
        json.dumps(
            {"options": asdict(opts), "label_files": [str(s.path) for s in scenes], "command": command},
            indent=2,
            default=str,
        )
        + "\n"
    )
    return out / "manifest.csv"


def _best_flight(scene: OrthoScene, site: Site, flight: FlightOptions, rng: np.random.Generator) -> list:
    """Of a few random flights, the one that sees the least no-data and the least mirrored imagery."""
    best, best_score = None, -np.inf
    for _ in range(8):
        cams = flight_cameras(site, flight, rng, scene)
        score = 0.0
        for cam in cams[:: max(1, len(cams) // 5)]:
            view = scene.render(cam)
            score += float(view.hit.mean()) - 0.5 * scene.last_mirrored
        if score > best_score:
            best, best_score = cams, score
    return best


def _disc_safe_fraction(scene: OrthoScene, x: float, y: float, radius_px: float) -> float:
    """Share of the labelled-safe pixels in the site disc (a check of the site against its label)."""
    h, w = scene.shape
    r = int(np.ceil(radius_px))
    yy, xx = np.mgrid[-r : r + 1, -r : r + 1]
    keep = xx**2 + yy**2 <= radius_px**2
    cols, rows = np.clip(int(x) + xx[keep], 0, w - 1), np.clip(int(y) + yy[keep], 0, h - 1)
    return float(scene.safe[rows, cols].mean())
