"""Validation flights (paper: "Data Acquisition -- Validation Dataset"): 10-second videos that hold a
site at the image centre while the camera moves (tilt 45-90 degrees down, distance 5-20 m), a
manifest `video,label,square` whose label comes from the label mesh at the site, a picker of N safe
and N unsafe sites, and the bundled sample flight for `payload replay`."""

from __future__ import annotations

import csv
import json
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial import cKDTree

from .augment import to_uint8
from .camera import Camera, intrinsics, look_at
from .progress import progress
from .render import Lighting, Renderer
from .scene import LabelledScene
from .terrain import MATERIALS

MATERIAL_NAMES = list(MATERIALS)


@dataclass(frozen=True)
class Site:
    """A validation site in local scene coordinates, with its label-mesh verdict."""

    name: str
    x: float
    y: float
    z: float
    label: str  # "safe" or "unsafe"
    radius: float
    safe_fraction: float  # of the label samples over the site disc
    kind: str  # material under the centre (procedural) or "survey"


@dataclass(frozen=True)
class FlightOptions:
    """One validation flight's timing, image and path ranges."""

    seconds: float = 10.0
    fps: float = 10.0
    width: int = 640
    height: int = 480
    hfov_deg: float = 65.0
    min_distance_m: float = 5.0
    max_distance_m: float = 20.0
    min_tilt_deg: float = 45.0  # below the horizon
    max_tilt_deg: float = 90.0  # straight down
    blur_px: float = 0.7  # lens/compression softness (also keeps the MP4 small)

    @property
    def frames(self) -> int:
        return max(1, round(self.seconds * self.fps))


def _disc_offsets(radius: float) -> np.ndarray:
    """Centre plus two rings of sample offsets covering a disc."""
    ang = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    rings = [np.zeros((1, 2))]
    for r in (radius / 2, radius):
        rings.append(np.stack([r * np.cos(ang), r * np.sin(ang)], axis=1))
    return np.concatenate(rings)


def pick_sites(
    scene: LabelledScene, count: int, radius: float, seed: int, safe_level: float = 0.5
) -> list[Site]:
    """`count` safe sites (every sample over the disc safe) and `count` unsafe ones (at least 80%
    unsafe, centre unsafe), at least 4 radii apart, unsafe ones spread over kinds of terrain."""
    if count < 1:
        raise ValueError("--count must be at least 1")
    renderer = Renderer(scene.mesh)
    rng = np.random.default_rng([seed, 3])
    xmin, ymin, xmax, ymax = scene.aim_bounds
    n = 4000
    centres = np.stack(
        [rng.uniform(xmin + radius, xmax - radius, n), rng.uniform(ymin + radius, ymax - radius, n)], 1
    )
    offsets = _disc_offsets(radius)
    pts = (centres[:, None, :] + offsets[None]).reshape(-1, 2)
    z, safety = renderer.surface_at(pts)
    z, safety = z.reshape(n, -1), safety.reshape(n, -1)
    ok = np.isfinite(z).all(axis=1)
    safe_frac = (safety > safe_level).mean(axis=1)
    kinds = _kinds(scene, centres)
    chosen: list[Site] = []
    for label, cond in (
        ("safe", ok & (safe_frac == 1.0)),
        ("unsafe", ok & (safe_frac <= 0.2) & (safety[:, 0] <= safe_level)),
    ):
        idx = np.flatnonzero(cond)
        picked: list[int] = []
        by_kind: dict[str, list[int]] = {}
        for i in idx:
            by_kind.setdefault(kinds[i], []).append(int(i))
        queues = list(by_kind.values())
        while len(picked) < count and any(queues):
            for q in queues:
                while q:
                    i = q.pop(0)
                    if all(
                        np.hypot(*(centres[i] - centres[j])) > 4 * radius
                        for j in picked + [s_i for s_i in _ids(chosen, centres)]
                    ):
                        picked.append(i)
                        break
                if len(picked) == count:
                    break
        if len(picked) < count:
            raise ValueError(
                f"found only {len(picked)} {label} sites of radius {radius} m; lower --count or --radius"
            )
        for i in picked:
            chosen.append(
                Site(
                    f"{label}_{len(chosen):03d}",
                    float(centres[i, 0]),
                    float(centres[i, 1]),
                    float(z[i, 0]),
                    label,
                    radius,
                    float(safe_frac[i]),
                    kinds[i],
                )
            )
    return chosen


def _ids(sites: list[Site], centres: np.ndarray) -> list[int]:
    """Indices of already chosen sites in `centres` (nearest match)."""
    return [int(np.argmin(np.hypot(centres[:, 0] - s.x, centres[:, 1] - s.y))) for s in sites]


def _kinds(scene: LabelledScene, xy: np.ndarray, tree: cKDTree | None = None) -> list[str]:
    """Material of the nearest mesh vertex (procedural scenes), else 'survey'."""
    mat = scene.mesh.material
    if (mat < 0).all():
        return ["survey"] * len(xy)
    tree = tree or cKDTree(scene.mesh.vertices[:, :2])
    _, nearest = tree.query(xy)
    return [MATERIAL_NAMES[m] if m >= 0 else "survey" for m in mat[nearest]]


def write_sites(path: Path, sites: list[Site]) -> None:
    """CSV with one row per site (local coordinates)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(asdict(sites[0])))
        writer.writeheader()
        writer.writerows(asdict(s) for s in sites)


def read_sites(path: Path) -> list[Site]:
    """Read a sites CSV written by `write_sites`."""
    try:
        with open(path, newline="") as fh:
            rows = list(csv.DictReader(fh))
        sites = [
            Site(
                r["name"],
                float(r["x"]),
                float(r["y"]),
                float(r["z"]),
                r["label"],
                float(r["radius"]),
                float(r["safe_fraction"]),
                r["kind"],
            )
            for r in rows
        ]
    except (KeyError, ValueError) as exc:
        raise ValueError(f"{path}: not a sites CSV from `sites` ({exc})") from exc
    if not sites:
        raise ValueError(f"{path}: lists no sites (write one with `python -m tools.dataset sites`)")
    return sites


def flight_cameras(
    site: Site, opts: FlightOptions, rng: np.random.Generator, renderer: Renderer
) -> list[Camera]:
    """Cameras that keep the site at the image centre while distance, tilt and azimuth drift."""
    d0, d1 = rng.uniform(opts.min_distance_m, opts.max_distance_m, 2)
    t0, t1 = np.radians(rng.uniform(opts.min_tilt_deg, opts.max_tilt_deg, 2))
    az0 = rng.uniform(0, 2 * np.pi)
    sweep = rng.uniform(np.radians(30), np.radians(120)) * rng.choice([-1, 1])
    fx, fy, cx, cy = intrinsics(opts.width, opts.height, opts.hfov_deg)
    target = np.array([site.x, site.y, site.z])
    cams = []
    for t in np.linspace(0.0, 1.0, opts.frames):
        d, tilt, az = d0 + (d1 - d0) * t, t0 + (t1 - t0) * t, az0 + sweep * t
        tilt = min(tilt, np.radians(89.5))  # keep a defined heading for look_at
        pos = target + d * np.array([np.cos(tilt) * np.cos(az), np.cos(tilt) * np.sin(az), np.sin(tilt)])
        ground, _ = renderer.surface_at(pos[None, :2])
        if np.isfinite(ground[0]) and ground[0] > pos[2] - 1.0:
            pos[2] = ground[0] + 1.0
        cams.append(Camera(opts.width, opts.height, fx, fy, cx, cy, pos, look_at(pos, target)))
    return cams


def _bgr(view_color: np.ndarray, blur_px: float) -> np.ndarray:
    img = cv2.cvtColor(to_uint8(view_color), cv2.COLOR_RGB2BGR)
    return cv2.GaussianBlur(img, (0, 0), blur_px) if blur_px > 0 else img


def _writer(path: Path, opts: FlightOptions) -> cv2.VideoWriter:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), opts.fps, (opts.width, opts.height))
    if not writer.isOpened():
        raise OSError(f"{path}: OpenCV cannot write MP4 (mp4v)")
    return writer


def render_videos(
    scene: LabelledScene,
    sites: list[Site],
    out: Path,
    opts: FlightOptions,
    seed: int,
    safe_level: float = 0.5,
) -> Path:
    """Render one MP4 per site plus `manifest.csv` (video,label,square) and `sites.csv`.

    `square` is the side in pixels of the central square that the site covers in every frame
    (its diameter at the farthest distance), for the majority vote of `payload validate`.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    renderer = Renderer(scene.mesh)
    rows = []
    for k, site in enumerate(progress(sites, "videos", total=len(sites))):
        rng = np.random.default_rng([seed, 4, k])
        cams = flight_cameras(site, opts, rng, renderer)
        light = Lighting(float(rng.uniform(30, 80)), float(rng.uniform(0, 360)), float(rng.uniform(0.3, 0.5)))
        name = f"{site.name}.mp4"
        writer = _writer(out / name, opts)
        far = max(float(np.linalg.norm(c.position - [site.x, site.y, site.z])) for c in cams)
        for cam in cams:
            writer.write(_bgr(renderer.render(cam, light).color, opts.blur_px))
        writer.release()
        square = max(4, int(2 * site.radius * cams[0].fx / far))
        rows.append({"video": name, "label": site.label, "square": square})
    manifest = out / "manifest.csv"
    with open(manifest, "w", newline="") as fh:
        writer_csv = csv.DictWriter(fh, fieldnames=["video", "label", "square"])
        writer_csv.writeheader()
        writer_csv.writerows(rows)
    write_sites(out / "sites.csv", sites)
    return manifest


def render_sample(
    scene: LabelledScene,
    out: Path,
    opts: FlightOptions,
    altitude: float,
    square: int,
    command: str,
    seed: int,
) -> dict:
    """A forward flight at `altitude` over a line chosen so that both safe and unsafe ground pass
    through the image centre; writes the MP4 and a JSON with intrinsics and per-frame truth."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    renderer = Renderer(scene.mesh)
    rng = np.random.default_rng([seed, 5])
    speed, tilt = 4.0, np.radians(70.0)
    length = speed * opts.seconds
    xmin, ymin, xmax, ymax = scene.aim_bounds
    best, best_score = None, -1.0
    tree = cKDTree(scene.mesh.vertices[:, :2])
    for _ in range(400):
        start = rng.uniform([xmin + 15, ymin + 15], [xmax - 15, ymax - 15])
        heading = rng.uniform(0, 2 * np.pi)
        line = start + np.outer(np.linspace(0, length, 40), [np.cos(heading), np.sin(heading)])
        if not ((line >= [xmin, ymin]) & (line <= [xmax, ymax])).all():
            continue
        _, safety = renderer.surface_at(line)
        bad = safety <= 0.5
        unsafe = float(bad.mean())
        kinds = len(set(np.array(_kinds(scene, line, tree), dtype=object)[bad]))
        score = min(unsafe, 1.0 - unsafe) + 0.1 * kinds  # balanced, and several kinds of obstacle
        if score > best_score:
            best, best_score = (start, heading), score
    if best is None:
        raise ValueError("scene too small for the sample flight")
    start, heading = best
    fwd = np.array([np.cos(heading), np.sin(heading), 0.0])
    fx, fy, cx, cy = intrinsics(opts.width, opts.height, opts.hfov_deg)
    light = Lighting(55.0, float(np.degrees(heading) + 120.0), 0.4)
    writer = _writer(out, opts)
    truth = []
    for t in progress(np.linspace(0.0, 1.0, opts.frames), "sample", total=opts.frames):
        xy = start + fwd[:2] * length * t
        z, _ = renderer.surface_at(xy[None])
        target = np.array([xy[0], xy[1], z[0]])
        pos = target - fwd * altitude / np.tan(tilt) + np.array([0, 0, altitude])
        cam = Camera(opts.width, opts.height, fx, fy, cx, cy, pos, look_at(pos, target))
        view = renderer.render(cam, light)
        writer.write(_bgr(view.color, opts.blur_px))
        m = view.mask() > 0
        r0, c0 = opts.height // 2 - square // 2, opts.width // 2 - square // 2
        truth.append(round(float(m[r0 : r0 + square, c0 : c0 + square].mean()), 4))
    writer.release()
    info = {
        "video": out.name,
        "width": opts.width,
        "height": opts.height,
        "fps": opts.fps,
        "frames": opts.frames,
        "fx": fx,
        "fy": fy,
        "cx": cx,
        "cy": cy,
        "hfov_deg": opts.hfov_deg,
        "altitude_m": altitude,
        "tilt_deg": 70.0,
        "speed_mps": speed,
        "source": scene.source,
        "truth_square_px": square,
        "central_square_safe_fraction": truth,
        "made_with": command,
    }
    out.with_suffix(".json").write_text(json.dumps(info, indent=2) + "\n")
    return info
