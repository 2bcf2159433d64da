"""Seeded procedural terrain: a colored height-field mesh with the kinds of sites the paper validated on.

Flat grass and dirt, a road and a runway with white markings, a raised pad with a sloped gravel edge
(the slope looks exactly like the level top), rough lava with cracks, rock mounds, bushes and a row of
tall vegetation, people, a football goal and posts, and a pond (flat: geometry calls it safe, so it
carries the manual unsafe override). Optional looks, each from its own random stream so that worlds
without them are unchanged: wide rivers, dry or bare ground with vehicle tracks, a web of trails
(animal and foot paths, thin pale or dark lines on open ground), concrete yards with
joints, stains and parked vehicles, houses (pitched or flat roofs in real roofing colours; a roof
carries the manual unsafe override, as water does: a flat roof is level, but no place to land).
Safety is NOT assigned here: labels come from geometry
(features.py, labels.py), so appearance correlates with safety only as much as the geometry makes it.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .mesh import SurfaceMesh, box_mesh, grid_faces, merge

# name: (base RGB, per-vertex color variation, render-time texture amplitude)
MATERIALS: dict[str, tuple[tuple[float, float, float], float, float]] = {
    "grass": ((0.30, 0.42, 0.16), 0.25, 0.30),
    "dirt": ((0.45, 0.36, 0.25), 0.20, 0.25),
    "asphalt": ((0.22, 0.22, 0.23), 0.10, 0.12),
    "marking": ((0.85, 0.85, 0.82), 0.05, 0.05),
    "gravel": ((0.52, 0.50, 0.46), 0.12, 0.45),
    "lava": ((0.20, 0.18, 0.17), 0.25, 0.50),
    "rock": ((0.42, 0.40, 0.38), 0.20, 0.35),
    "bush": ((0.20, 0.32, 0.12), 0.25, 0.45),
    "tree": ((0.14, 0.26, 0.10), 0.25, 0.50),
    "water": ((0.16, 0.22, 0.26), 0.08, 0.06),
    "person": ((0.60, 0.20, 0.20), 0.30, 0.10),
    "post": ((0.88, 0.88, 0.88), 0.03, 0.03),
    "moss": ((0.36, 0.40, 0.22), 0.25, 0.35),
    "river": ((0.30, 0.28, 0.20), 0.10, 0.10),
    "concrete": ((0.55, 0.54, 0.50), 0.12, 0.12),
    "vehicle": ((0.60, 0.60, 0.62), 0.40, 0.08),
    "roof": ((0.30, 0.30, 0.31), 0.10, 0.20),
}
WATER_MATERIALS = ("water", "river")
# river water as real ones look from above (linear RGB): silty brown, green, grey-blue, dark, pale
RIVER_COLORS = (
    (0.30, 0.27, 0.17),
    (0.20, 0.27, 0.18),
    (0.24, 0.29, 0.33),
    (0.09, 0.11, 0.12),
    (0.45, 0.44, 0.38),
)
# dry or bare ground as it looks from above (linear RGB): straw, pale bare soil, grey-beige, ochre
DRY_COLORS = (
    (0.55, 0.49, 0.33),
    (0.52, 0.50, 0.46),
    (0.47, 0.44, 0.38),
    (0.58, 0.45, 0.30),
)
# parked vehicles: (length, width, height) m and paint colours (white, silver, dark, red, blue)
VEHICLE_SIZES = ((4.5, 1.8, 1.5), (5.5, 2.0, 2.2), (6.1, 2.4, 2.6), (12.0, 2.5, 3.2))
VEHICLE_COLORS = (
    (0.85, 0.85, 0.85),
    (0.55, 0.56, 0.58),
    (0.10, 0.10, 0.11),
    (0.55, 0.08, 0.06),
    (0.10, 0.20, 0.45),
)
# roofing as it looks from above (linear RGB), with the pattern it shows: dark and brown asphalt
# shingles (courses), red clay tiles (courses), grey and pale metal (ribs), pale tar and gravel (flat)
ROOF_LOOKS = (
    ((0.13, 0.13, 0.14), "courses"),
    ((0.30, 0.30, 0.31), "courses"),
    ((0.27, 0.20, 0.14), "courses"),
    ((0.45, 0.17, 0.10), "courses"),
    ((0.55, 0.57, 0.58), "ribs"),
    ((0.22, 0.27, 0.30), "ribs"),
    ((0.62, 0.61, 0.58), "plain"),
)
MATERIAL_IDS = {name: i for i, name in enumerate(MATERIALS)}
TEXTURE_AMPLITUDE = np.array([m[2] for m in MATERIALS.values()], dtype=np.float32)
BASE_COLORS = np.array([m[0] for m in MATERIALS.values()], dtype=np.float32)


@dataclass(frozen=True)
class TerrainOptions:
    """Size of the procedural world."""

    size_m: float = 128.0  # side of the square world
    spacing_m: float = 0.125  # height-field grid spacing
    rivers: int = 0  # wide rivers across the world (0: the worlds every earlier seed gave)
    dry: float = 0.0  # chance that the world's grass and dirt are dry or bare, with tracks (0: never)
    yards: int = 0  # concrete yards (flat slabs with joints, stains, parked vehicles) per world
    houses: int = 0  # houses (pitched or flat roofs, labelled unsafe) per world
    trails: float = 0.0  # chance that the world's open ground is crossed by a web of trails (0: never)


def value_noise(rng: np.random.Generator, n: int, cells: int) -> np.ndarray:
    """Smooth noise in about [-1, 1] on an n x n grid with `cells` random knots per side."""
    knots = rng.standard_normal((cells + 1, cells + 1)).astype(np.float32)
    return cv2.resize(knots, (n, n), interpolation=cv2.INTER_CUBIC) / 1.5


def fbm(rng: np.random.Generator, n: int, size_m: float, scales_m: list[float]) -> np.ndarray:
    """Fractal noise: octaves at the given wavelengths, amplitude proportional to wavelength."""
    out = np.zeros((n, n), dtype=np.float32)
    total = 0.0
    for s in scales_m:
        out += s * value_noise(rng, n, max(2, int(size_m / s)))
        total += s
    return out / total


class _World:
    """Mutable height/material/color grids while the terrain is composed (one generation's state)."""

    def __init__(self, rng: np.random.Generator, opts: TerrainOptions) -> None:
        self.rng = rng
        self.n = round(opts.size_m / opts.spacing_m) + 1
        self.spacing = opts.spacing_m
        self.size = opts.size_m
        axis = np.arange(self.n) * opts.spacing_m
        self.x, self.y = np.meshgrid(axis, axis)
        self.h = np.zeros((self.n, self.n), dtype=np.float64)
        self.mat = np.full((self.n, self.n), MATERIAL_IDS["grass"], dtype=np.int16)
        self.override = np.zeros((self.n, self.n), dtype=bool)
        self.tint = np.ones((self.n, self.n, 3), dtype=np.float32)
        self.objects: list[SurfaceMesh] = []
        self.sites: list[tuple[float, float, float]] = []  # placed feature discs (x, y, r)

    def noise(self, scales_m: list[float]) -> np.ndarray:
        return fbm(self.rng, self.n, self.size, scales_m)

    def disc(self, cx: float, cy: float, r: float) -> np.ndarray:
        return (self.x - cx) ** 2 + (self.y - cy) ** 2 <= r * r

    def height_at(self, x: float, y: float) -> float:
        i = int(np.clip(round(y / self.spacing), 0, self.n - 1))
        j = int(np.clip(round(x / self.spacing), 0, self.n - 1))
        return float(self.h[i, j])

    def add_box(
        self,
        x: float,
        y: float,
        size: tuple[float, ...],
        material: str,
        yaw: float,
        color: np.ndarray | None = None,
    ) -> None:
        """A box standing on the ground at (x, y), coloured `color`, or by default the material's
        colour varied with the world's random stream."""
        verts, faces = box_mesh(np.array([x, y, self.height_at(x, y) - 0.05]), np.array(size), yaw)
        if color is None:
            base = np.array(MATERIALS[material][0], dtype=np.float32)
            color = np.clip(base * (1 + MATERIALS[material][1] * self.rng.uniform(-1, 1, 3)), 0, 1)
        self.objects.append(
            SurfaceMesh(
                vertices=verts,
                faces=faces,
                colors=np.tile(color, (len(verts), 1)),
                material=np.full(len(verts), MATERIAL_IDS[material]),
                override=np.zeros(len(verts), dtype=bool),
            )
        )


def _strip_distance(w: _World, p0: tuple[float, float], angle: float) -> tuple[np.ndarray, np.ndarray]:
    """(along, across) coordinates of every grid point relative to a line through p0 at `angle`."""
    c, s = np.cos(angle), np.sin(angle)
    dx, dy = w.x - p0[0], w.y - p0[1]
    return dx * c + dy * s, -dx * s + dy * c


def _runway(w: _World) -> None:
    rng = w.rng
    p0 = (rng.uniform(0.3, 0.7) * w.size, rng.uniform(0.3, 0.7) * w.size)
    angle = rng.uniform(0, np.pi)
    half = rng.uniform(8.0, 11.0)
    along, across = _strip_distance(w, p0, angle)
    strip = np.abs(across) <= half
    w.mat[strip] = MATERIAL_IDS["asphalt"]
    dash = (np.mod(along, 40.0) < 24.0) & (np.abs(across) <= 0.45)
    edge = strip & (np.abs(np.abs(across) - (half - 1.0)) <= 0.45)
    keys = strip & (np.abs(along - rng.uniform(-20, 20)) <= 15.0) & (np.mod(across + half, 3.0) < 1.5)
    keys &= np.abs(across) < half - 2.0
    w.mat[dash | edge | keys] = MATERIAL_IDS["marking"]
    w.sites.append((p0[0], p0[1], 0.0))
    w.strips.append((p0, angle, half + 2.0))


def _road(w: _World) -> None:
    rng = w.rng
    p0 = (rng.uniform(0.2, 0.8) * w.size, rng.uniform(0.2, 0.8) * w.size)
    angle = rng.uniform(0, np.pi)
    along, across = _strip_distance(w, p0, angle)
    across = across - rng.uniform(3, 8) * np.sin(along / rng.uniform(25, 45))
    half = rng.uniform(3.0, 4.0)
    strip = np.abs(across) <= half
    w.mat[strip] = MATERIAL_IDS["asphalt"]
    centre = (np.abs(across) <= 0.12) & (np.mod(along, 9.0) < 3.0)
    edge = np.abs(np.abs(across) - (half - 0.3)) <= 0.12
    w.mat[strip & (centre | edge)] = MATERIAL_IDS["marking"]
    w.strips.append((p0, angle, half + 4.0))


def _plateau(w: _World, cx: float, cy: float, r: float) -> None:
    """A raised pad: level gravel top (safe) with sloped gravel edges (unsafe) that look the same."""
    rng = w.rng
    height = rng.uniform(1.5, 3.5)
    slope = np.radians(rng.uniform(12.0, 30.0))
    run = height / np.tan(slope)
    half = r * 0.7
    inside = np.minimum(half - np.abs(w.x - cx), half - np.abs(w.y - cy))  # signed distance into square
    rise = height * np.clip((inside + run) / run, 0.0, 1.0)
    w.h += rise
    w.mat[inside > -run] = MATERIAL_IDS["gravel"]


def _gravel_pad(w: _World, cx: float, cy: float, r: float) -> None:
    """Level gravel, same look as the plateau's slopes."""
    w.mat[w.disc(cx, cy, r * 0.8)] = MATERIAL_IDS["gravel"]


def _lava(w: _World, cx: float, cy: float, r: float) -> None:
    """Rough lava with cracks; a mossy rim."""
    rng = w.rng
    d = np.sqrt((w.x - cx) ** 2 + (w.y - cy) ** 2)
    weight = np.clip((r - d) / 3.0, 0.0, 1.0)
    rough = w.noise([4.0, 1.5, 0.6]) * rng.uniform(0.5, 0.9)
    h = rough * weight
    for _ in range(rng.integers(3, 7)):
        angle = rng.uniform(0, np.pi)
        off = rng.uniform(-r * 0.6, r * 0.6)
        _, across = _strip_distance(w, (cx, cy), angle)
        wiggle = 0.4 * w.noise([3.0])
        crack = np.abs(across - off - wiggle) < rng.uniform(0.15, 0.4)
        h = np.where(crack & (weight > 0), h - rng.uniform(0.4, 1.0) * weight, h)
    w.h += h
    w.mat[weight > 0.3] = MATERIAL_IDS["lava"]
    w.mat[(weight > 0.0) & (weight <= 0.3)] = MATERIAL_IDS["moss"]


def _rocks(w: _World, cx: float, cy: float, r: float) -> None:
    rng = w.rng
    for _ in range(rng.integers(4, 10)):
        x, y = cx + rng.uniform(-r, r) * 0.8, cy + rng.uniform(-r, r) * 0.8
        s = rng.uniform(0.4, 1.6)
        bump = rng.uniform(0.3, 1.5) * np.exp(-((w.x - x) ** 2 + (w.y - y) ** 2) / (2 * s * s))
        w.h += bump * (1.0 + 0.15 * w.noise([0.8]))
        w.mat[bump > 0.08] = MATERIAL_IDS["rock"]


def _vegetation(w: _World, cx: float, cy: float, r: float, row: bool) -> None:
    """Bushes (0.5-1.5 m) scattered, or a row of tall trees (3-8 m) along a line."""
    rng = w.rng
    count = rng.integers(6, 12)
    angle = rng.uniform(0, np.pi)
    rough = w.noise([1.0, 0.4])
    canopy_h = np.zeros_like(w.h)
    for k in range(count):
        if row:
            t = (k / max(1, count - 1) - 0.5) * 1.6 * r
            x, y = cx + t * np.cos(angle), cy + t * np.sin(angle)
            tall, s = rng.uniform(3.0, 8.0), rng.uniform(1.0, 2.0)
        else:
            x, y = cx + rng.uniform(-r, r) * 0.8, cy + rng.uniform(-r, r) * 0.8
            tall, s = rng.uniform(0.5, 1.5), rng.uniform(0.4, 1.0)
        bump = tall * np.exp(-((((w.x - x) ** 2 + (w.y - y) ** 2) / (2 * s * s)) ** 2))
        canopy_h = np.maximum(canopy_h, np.where(bump > 0.1 * tall, bump, 0.0))
    canopy = canopy_h > 0
    w.h += canopy_h * (1 + 0.15 * rough)
    w.mat[canopy] = MATERIAL_IDS["tree" if row else "bush"]


def _pond(w: _World, cx: float, cy: float, r: float) -> None:
    """A flat water surface a little below its banks; geometry calls it safe, so it is overridden unsafe."""
    rng = w.rng
    shape = r * (0.7 + 0.2 * w.noise([6.0]))
    d = np.sqrt((w.x - cx) ** 2 + (w.y - cy) ** 2)
    level = w.height_at(cx, cy) - rng.uniform(0.1, 0.3)
    water = d < shape
    bank = (d < shape + 1.5) & ~water
    w.h[water] = level
    w.h[bank] = np.minimum(w.h[bank], level + (d[bank] - shape[bank]) * 0.15 + 0.02)
    w.mat[water] = MATERIAL_IDS["water"]
    w.mat[bank] = MATERIAL_IDS["dirt"]
    w.override[water] = True


def _river(w: _World, rng: np.random.Generator) -> None:
    """A wide meandering river: flat water (geometry calls it safe, so it is overridden unsafe) between
    sloped banks, in one of the colours real rivers show, with its own random draws (`rng`)."""
    p0 = (rng.uniform(0.3, 0.7) * w.size, rng.uniform(0.3, 0.7) * w.size)
    angle = rng.uniform(0, np.pi)
    along, across = _strip_distance(w, p0, angle)
    across = across - rng.uniform(4, 12) * np.sin(along / rng.uniform(20, 50) + rng.uniform(0, 6.3))
    half = rng.uniform(5.0, 16.0)
    bank_w = rng.uniform(1.5, 3.0)
    water = np.abs(across) <= half
    bank = (np.abs(across) <= half + bank_w) & ~water
    k = max(3, round(20.0 / w.spacing) | 1)
    level = cv2.blur(w.h.astype(np.float32), (k, k)).astype(np.float64) - rng.uniform(0.3, 0.7)
    w.h[water] = level[water]
    t = (np.abs(across[bank]) - half) / bank_w  # 0 at the water's edge, 1 at the top of the bank
    w.h[bank] = level[bank] + t * (w.h[bank] - level[bank])
    w.mat[water] = MATERIAL_IDS["river"]
    w.mat[bank] = MATERIAL_IDS["dirt" if rng.random() < 0.5 else "grass"]
    base = np.array(MATERIALS["river"][0], dtype=np.float32)
    color = np.array(RIVER_COLORS[rng.integers(len(RIVER_COLORS))], dtype=np.float32)
    w.tint[water] = color * rng.uniform(0.85, 1.15) / base
    w.override[water] = True
    w.strips.append((p0, angle, half + bank_w + 12.0))


def _dry_ground(w: _World, rng: np.random.Generator) -> None:
    """Dry or bare ground: grass and dirt take one of `DRY_COLORS` (patchy), crossed by vehicle tracks
    (pairs of lighter or darker lines; appearance only, the ground stays as flat as it was)."""
    ground = (w.mat == MATERIAL_IDS["grass"]) | (w.mat == MATERIAL_IDS["dirt"])
    base = BASE_COLORS[w.mat]
    color = np.array(DRY_COLORS[rng.integers(len(DRY_COLORS))], dtype=np.float32)
    patch = 1.0 + 0.12 * fbm(rng, w.n, w.size, [20.0, 6.0])[..., None]
    tint = color * patch / base
    for _ in range(rng.integers(2, 7)):
        p0 = (rng.uniform(0, w.size), rng.uniform(0, w.size))
        along, across = _strip_distance(w, p0, rng.uniform(0, np.pi))
        across = across - rng.uniform(0, 10) * np.sin(along / rng.uniform(30, 90))
        gauge, width = rng.uniform(1.4, 2.0), rng.uniform(0.2, 0.5)
        track = np.abs(np.abs(across) - gauge / 2) <= width / 2
        tint[track] *= rng.choice([rng.uniform(1.2, 1.5), rng.uniform(0.7, 0.85)])
    w.tint[ground] = tint[ground]


def _trails(w: _World, rng: np.random.Generator) -> None:
    """A web of trails on the open ground (grass and dirt): meandering lines 0.1-0.4 m wide, mostly
    paler than the ground (trodden, dusty), some darker, and short criss-crossing scuffs, as grazed
    pasture and dry fields show from above. Appearance only: the ground stays as flat as it was."""
    ground = (w.mat == MATERIAL_IDS["grass"]) | (w.mat == MATERIAL_IDS["dirt"])
    px = 1.0 / w.spacing
    shift = 4  # cv2 fixed-point bits: sub-cell line positions
    gain = np.ones((w.n, w.n), dtype=np.float32)
    for family, count in (("trail", rng.integers(30, 150)), ("scuff", rng.integers(50, 400))):
        for _ in range(count):
            x, y = rng.uniform(0, w.size, 2)
            heading = rng.uniform(0, 2 * np.pi)
            steps, step = (rng.integers(20, 150), 1.0) if family == "trail" else (rng.integers(4, 20), 0.5)
            turns = np.cumsum(rng.normal(0.0, rng.uniform(0.03, 0.25), steps))
            path = np.cumsum(step * np.stack([np.cos(heading + turns), np.sin(heading + turns)], 1), 0)
            cells = np.vstack([[0.0, 0.0], path]) * px + np.array([x, y]) * px
            width = max(1, round(rng.uniform(0.1, 0.4) * px))
            lo = np.maximum(np.floor(cells.min(0)) - width - 2, 0).astype(int)
            hi = np.minimum(np.ceil(cells.max(0)) + width + 3, w.n).astype(int)
            if (hi <= lo).any():
                continue  # wandered off the world
            layer = np.zeros((hi[1] - lo[1], hi[0] - lo[0]), dtype=np.uint8)
            line = np.round((cells - lo) * (1 << shift)).astype(np.int32)
            cv2.polylines(layer, [line], False, 255, width, cv2.LINE_AA, shift)
            strength = rng.uniform(1.1, 1.45) if rng.random() < 0.8 else rng.uniform(0.75, 0.9)
            gain[lo[1] : hi[1], lo[0] : hi[0]] *= 1.0 + layer.astype(np.float32) / 255.0 * (strength - 1.0)
    w.tint[ground] *= gain[ground][:, None]


def _yard(w: _World, rng: np.random.Generator, placed: list[tuple[float, float, float]]) -> None:
    """A concrete yard: a flat slab (level enough to be safe) with joints and stains, vehicles parked
    in a row along one side (unsafe by geometry). Placed clear of the strips and the discs in `placed`
    (to which its own enclosing disc is added); none when nothing fits."""
    keep_out = list(placed)
    for _ in range(200):
        a, b = rng.uniform(14.0, 32.0, 2)
        cx, cy = rng.uniform(a / 2 + 3, w.size - a / 2 - 3), rng.uniform(b / 2 + 3, w.size - b / 2 - 3)
        r = 0.5 * np.hypot(a, b)
        if any((cx - x) ** 2 + (cy - y) ** 2 < (r + pr + 2) ** 2 for x, y, pr in keep_out):
            continue
        if any(_line_distance(cx, cy, p0, ang) < r + half for p0, ang, half in w.strips):
            continue
        break
    else:
        return
    placed.append((cx, cy, r))
    slab = (np.abs(w.x - cx) <= a / 2) & (np.abs(w.y - cy) <= b / 2)
    design = np.column_stack([w.x[slab] - cx, w.y[slab] - cy, np.ones(int(slab.sum()))])
    plane = np.linalg.lstsq(design, w.h[slab], rcond=None)[0]  # the ground's mean tilt, as built
    w.h[slab] = design @ plane + 0.05
    w.mat[slab] = MATERIAL_IDS["concrete"]
    joint = rng.uniform(3.0, 6.0)
    lines = (np.mod(w.x - cx, joint) < w.spacing) | (np.mod(w.y - cy, joint) < w.spacing)
    stains = fbm(rng, w.n, w.size, [3.0, 1.0]) > rng.uniform(0.3, 0.6)
    shade = 1.0 + 0.1 * fbm(rng, w.n, w.size, [8.0, 2.0])
    tint = np.where(lines, rng.uniform(0.6, 0.85), 1.0) * shade
    tint *= np.where(stains, rng.uniform(0.55, 0.85), 1.0)
    w.tint[slab] = (tint[slab] * rng.uniform(0.8, 1.2))[:, None]
    size = VEHICLE_SIZES[rng.integers(len(VEHICLE_SIZES))]
    x = cx - a / 2 + 1.0
    y = cy + (b / 2 - size[0] / 2 - 0.8) * rng.choice([-1.0, 1.0])
    while x + size[1] < cx + a / 2 - 1.0 and rng.random() < 0.85:
        if rng.random() < 0.8:
            yaw = rng.normal(0, 0.03)
            paint = np.array(VEHICLE_COLORS[rng.integers(len(VEHICLE_COLORS))], dtype=np.float32)
            w.add_box(
                x + size[1] / 2, y, (size[1], size[0], size[2]), "vehicle", yaw, paint * rng.uniform(0.9, 1.1)
            )
        x += size[1] + rng.uniform(0.6, 1.5)


def _free_rect(
    w: _World, rng: np.random.Generator, placed: list[tuple[float, float, float]], sides: tuple[float, float]
) -> tuple[float, float, float] | None:
    """Centre (x, y) and enclosing radius of a rectangle with sides drawn from `sides`, clear of the
    strips and the discs in `placed` (added to them); None when nothing fits in 200 draws."""
    for _ in range(200):
        a, b = rng.uniform(*sides, 2)
        r = 0.5 * float(np.hypot(a, b))
        cx, cy = rng.uniform(r + 3, w.size - r - 3, 2)
        if any((cx - x) ** 2 + (cy - y) ** 2 < (r + pr + 2) ** 2 for x, y, pr in placed):
            continue
        if any(_line_distance(cx, cy, p0, ang) < r + half for p0, ang, half in w.strips):
            continue
        placed.append((cx, cy, r))
        return float(cx), float(cy), r
    return None


def _house(w: _World, rng: np.random.Generator, placed: list[tuple[float, float, float]]) -> None:
    """A house: walls 2.5-7 m high on a rotated rectangular footprint, under a gable roof (20-40
    degrees, ridge along the long side), a hip roof, or a flat roof with a parapet and rooftop units.
    The roof takes one of `ROOF_LOOKS`, with its courses or ribs running along the eaves; every roof
    cell is overridden unsafe (a flat roof is level, and still no place to land). Own draws (`rng`)."""
    spot = _free_rect(w, rng, placed, (7.0, 18.0))
    if spot is None:
        return
    cx, cy, r = spot
    length, width = sorted(rng.uniform(7.0, min(18.0, 1.4 * r), 2), reverse=True)
    yaw = rng.uniform(0, np.pi)
    along, across = _strip_distance(w, (cx, cy), yaw)  # along the ridge, across it
    foot = (np.abs(along) <= length / 2) & (np.abs(across) <= width / 2)
    if not foot.any():
        return
    base = float(np.min(w.h[foot]))
    eaves = base + rng.uniform(2.5, 7.0)
    kind = rng.choice(["gable", "hip", "flat"], p=[0.5, 0.25, 0.25])
    pitch = np.tan(np.radians(rng.uniform(20.0, 40.0)))
    to_eave = np.minimum(width / 2 - np.abs(across), length / 2 - np.abs(along))
    if kind == "gable":
        rise = (width / 2 - np.abs(across)) * pitch
    elif kind == "hip":
        rise = to_eave * pitch
    else:
        rise = np.where(to_eave < 0.3, 0.6, 0.0)  # a parapet round the edge
    w.h[foot] = eaves + rise[foot]
    look = ROOF_LOOKS[rng.integers(len(ROOF_LOOKS))]
    color = np.array(look[0], dtype=np.float32) * rng.uniform(0.85, 1.15)
    period = {"courses": rng.uniform(0.25, 0.45), "ribs": rng.uniform(0.4, 0.9), "plain": 1.0}[look[1]]
    # courses and ribs: a periodic shade across the slope (courses) or down it (ribs)
    coord = np.abs(across) if look[1] == "courses" else along
    wave = 0.5 + 0.5 * np.cos(2 * np.pi * coord / period)
    pattern = 1.0 - (0.25 if look[1] != "plain" else 0.0) * wave
    pattern = pattern * (1.0 + 0.12 * fbm(rng, w.n, w.size, [4.0, 1.0, 0.4]))
    if kind != "flat":  # ridge and hip lines a little darker or lighter
        pattern = np.where(np.abs(across) < 0.2, pattern * rng.uniform(0.7, 1.3), pattern)
    w.mat[foot] = MATERIAL_IDS["roof"]
    w.tint[foot] = (color / np.array(MATERIALS["roof"][0], dtype=np.float32)) * pattern[foot][:, None]
    w.override[foot] = True
    if kind == "flat":
        for _ in range(rng.integers(1, 4)):  # rooftop units
            u, v = (
                rng.uniform(-length / 2 + 1.5, length / 2 - 1.5),
                rng.uniform(-width / 2 + 1.5, width / 2 - 1.5),
            )
            x, y = cx + u * np.cos(yaw) - v * np.sin(yaw), cy + u * np.sin(yaw) + v * np.cos(yaw)
            size = (*rng.uniform(0.8, 2.0, 2), rng.uniform(0.6, 1.5))
            w.add_box(x, y, size, "vehicle", yaw)


def _goal_and_posts(w: _World, cx: float, cy: float, r: float) -> None:
    """A football goal (posts and crossbar, 7.3 x 2.4 m) and free-standing posts on grass."""
    rng = w.rng
    yaw = rng.uniform(0, np.pi)
    c, s = np.cos(yaw), np.sin(yaw)
    for side in (-3.66, 3.66):
        w.add_box(cx + side * c, cy + side * s, (0.12, 0.12, 2.44), "post", yaw)
    z = w.height_at(cx, cy) + 2.32
    verts, faces = box_mesh(np.array([cx, cy, z]), np.array([7.44, 0.12, 0.12]), yaw)
    w.objects.append(
        SurfaceMesh(
            vertices=verts,
            faces=faces,
            colors=np.tile(np.array(MATERIALS["post"][0], dtype=np.float32), (8, 1)),
            material=np.full(8, MATERIAL_IDS["post"]),
            override=np.zeros(8, dtype=bool),
        )
    )
    for _ in range(rng.integers(2, 5)):
        x, y = cx + rng.uniform(-r, r) * 0.8, cy + rng.uniform(-r, r) * 0.8
        w.add_box(x, y, (0.15, 0.15, rng.uniform(1.0, 3.0)), "post", rng.uniform(0, np.pi))


def _person(w: _World, x: float, y: float) -> None:
    w.add_box(x, y, (0.45, 0.3, 1.75), "person", w.rng.uniform(0, np.pi))


PLACERS = {
    "plateau": _plateau,
    "gravel_pad": _gravel_pad,
    "lava": _lava,
    "rocks": _rocks,
    "bushes": lambda w, x, y, r: _vegetation(w, x, y, r, row=False),
    "trees": lambda w, x, y, r: _vegetation(w, x, y, r, row=True),
    "pond": _pond,
    "goal": _goal_and_posts,
}
FEATURES = tuple(PLACERS)


def _place_discs(
    w: _World, count: int, keep_out: list[tuple[float, float, float]]
) -> list[tuple[float, float, float]]:
    """Non-overlapping feature discs away from the runway/road strips and the `keep_out` discs
    (rejection sampling)."""
    placed: list[tuple[float, float, float]] = []
    for _ in range(2000):
        if len(placed) == count:
            break
        r = w.rng.uniform(7.0, 12.0)
        x, y = w.rng.uniform(r + 4, w.size - r - 4, 2)
        if any((x - px) ** 2 + (y - py) ** 2 < (r + pr + 3) ** 2 for px, py, pr in placed + keep_out):
            continue
        if any(_line_distance(x, y, p0, a) < r + half for p0, a, half in w.strips):
            continue
        placed.append((x, y, r))
    return placed


def _line_distance(x: float, y: float, p0: tuple[float, float], angle: float) -> float:
    return abs(-(x - p0[0]) * np.sin(angle) + (y - p0[1]) * np.cos(angle))


def generate_terrain(seed: int, opts: TerrainOptions | None = None) -> SurfaceMesh:
    """Build the colored procedural terrain for `seed` (same seed, same mesh)."""
    opts = opts or TerrainOptions()
    rng = np.random.default_rng(seed)
    w = _World(rng, opts)
    w.strips = []
    # Gentle undulation (slopes well under the 8 degree verticality limit) plus centimetre roughness.
    w.h += rng.uniform(0.5, 1.2) * w.noise([60.0, 30.0])
    w.h += 0.012 * w.noise([0.5, 0.25])
    dirt = w.noise([12.0, 5.0]) > rng.uniform(0.25, 0.45)
    w.mat[dirt] = MATERIAL_IDS["dirt"]
    _runway(w)
    _road(w)
    for k in range(opts.rivers):  # own random stream: rivers=0 leaves every other draw as it was
        _river(w, np.random.default_rng([seed, 7919, k]))
    kinds = list(FEATURES) + list(rng.choice(FEATURES, 3))
    rng.shuffle(kinds)
    # yards and dry ground have their own random streams: yards=0 and dry=0 leave every world as it was
    yards: list[tuple[float, float, float]] = []
    for k in range(opts.yards):
        _yard(w, np.random.default_rng([seed, 7937, k]), yards)
    for k in range(opts.houses):  # own stream, after the yards: houses=0 leaves every world as it was
        _house(w, np.random.default_rng([seed, 7949, k]), yards)
    for (x, y, r), kind in zip(_place_discs(w, len(kinds), yards), kinds, strict=False):
        PLACERS[kind](w, x, y, r)
    for _ in range(rng.integers(3, 7)):
        _person(w, *rng.uniform(5, w.size - 5, 2))
    looks = np.random.default_rng([seed, 7921])
    if opts.dry > 0 and looks.random() < opts.dry:
        _dry_ground(w, looks)
    trails = np.random.default_rng([seed, 7951])  # own stream: trails=0 leaves every world as it was
    if opts.trails > 0 and trails.random() < opts.trails:
        _trails(w, trails)
    return _to_mesh(w)


def _to_mesh(w: _World) -> SurfaceMesh:
    """Turn the grids into the colored mesh, with patchy color variation per material."""
    base = BASE_COLORS
    var = np.array([m[1] for m in MATERIALS.values()], dtype=np.float32)
    patches = np.stack([w.noise([6.0, 2.0, 0.7]) for _ in range(3)], axis=-1)
    lum = w.noise([10.0, 3.0])[..., None]
    colors = base[w.mat] * (1.0 + var[w.mat][..., None] * (0.6 * lum + 0.4 * patches)) * w.tint
    verts = np.stack([w.x, w.y, w.h], axis=-1).reshape(-1, 3)
    ground = SurfaceMesh(
        vertices=verts,
        faces=grid_faces(w.n, w.n),
        colors=np.clip(colors, 0.0, 1.0).reshape(-1, 3),
        material=w.mat.ravel(),
        override=w.override.ravel(),
    )
    return merge([ground, *w.objects])
