"""Surface meshes: the colored/label mesh container, height-field and 2.5D Delaunay triangulation,
box primitives, merging, and slicing of large surveys into overlapping chunks."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import Delaunay

NO_MATERIAL = -1


@dataclass
class SurfaceMesh:
    """A triangle mesh with per-vertex appearance and safety attributes, in local metres.

    `origin` is added back to recover survey coordinates (embree works in float32, so surveys in UTM are
    shifted near zero). `material` indexes the procedural texture table (-1: none, colors are final).
    `override` marks manually unsafe vertices (water); `safety` is the smoothed label in [0, 1].
    """

    vertices: np.ndarray
    faces: np.ndarray
    colors: np.ndarray
    material: np.ndarray
    override: np.ndarray
    origin: np.ndarray = field(default_factory=lambda: np.zeros(3))
    safety: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.vertices = np.asarray(self.vertices, dtype=np.float64)
        self.faces = np.asarray(self.faces, dtype=np.int64)
        self.colors = np.asarray(self.colors, dtype=np.float32)
        self.material = np.asarray(self.material, dtype=np.int16)
        self.override = np.asarray(self.override, dtype=bool)

    @property
    def bounds_xy(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the vertices."""
        lo = self.vertices[:, :2].min(axis=0)
        hi = self.vertices[:, :2].max(axis=0)
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])

    def face_normals(self) -> np.ndarray:
        """Unit face normals (zero-area faces give (0, 0, 1))."""
        tri = self.vertices[self.faces]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        length = np.linalg.norm(n, axis=1, keepdims=True)
        flat = length[:, 0] == 0
        n[flat] = (0.0, 0.0, 1.0)
        length[flat] = 1.0
        return n / length

    def face_areas(self) -> np.ndarray:
        """Triangle areas in square metres."""
        tri = self.vertices[self.faces]
        return 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)


def grid_faces(rows: int, cols: int) -> np.ndarray:
    """Two counter-clockwise (upward-facing) triangles per cell of a row-major vertex grid."""
    idx = np.arange(rows * cols).reshape(rows, cols)
    a = idx[:-1, :-1].ravel()
    b = idx[:-1, 1:].ravel()
    c = idx[1:, :-1].ravel()
    d = idx[1:, 1:].ravel()
    return np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])


def box_mesh(center: np.ndarray, size: np.ndarray, yaw: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """An axis-aligned (then yawed) box standing on `center` (its bottom face centre): vertices, faces."""
    sx, sy, sz = np.asarray(size, dtype=float) / (2.0, 2.0, 1.0)
    corners = np.array([[x, y, z] for z in (0.0, sz) for y in (-sy, sy) for x in (-sx, sx)])
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    verts = corners @ rot.T + np.asarray(center, dtype=float)
    faces = np.array(
        [
            [0, 2, 1],
            [1, 2, 3],  # bottom
            [4, 5, 6],
            [5, 7, 6],  # top
            [0, 1, 4],
            [1, 5, 4],  # -y
            [2, 6, 3],
            [3, 6, 7],  # +y
            [0, 4, 2],
            [2, 4, 6],  # -x
            [1, 3, 5],
            [3, 7, 5],  # +x
        ]
    )
    return verts, faces


def merge(meshes: list[SurfaceMesh]) -> SurfaceMesh:
    """Concatenate meshes that share one origin."""
    offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
    return SurfaceMesh(
        vertices=np.concatenate([m.vertices for m in meshes]),
        faces=np.concatenate([m.faces + o for m, o in zip(meshes, offsets, strict=True)]),
        colors=np.concatenate([m.colors for m in meshes]),
        material=np.concatenate([m.material for m in meshes]),
        override=np.concatenate([m.override for m in meshes]),
        origin=meshes[0].origin,
    )


def delaunay_25d(xy: np.ndarray, max_edge: float | None = None) -> np.ndarray:
    """2.5D triangulation of airborne points by their x, y (scipy Delaunay).

    Triangles with an edge longer than `max_edge` (default: 5x the median edge) are dropped, so gaps
    and the hull's long slivers stay holes (outside the survey: unsafe, nothing rendered).
    """
    faces = Delaunay(xy).simplices.astype(np.int64)
    p = xy[faces]
    edges = np.stack(
        [
            np.linalg.norm(p[:, 1] - p[:, 0], axis=1),
            np.linalg.norm(p[:, 2] - p[:, 1], axis=1),
            np.linalg.norm(p[:, 0] - p[:, 2], axis=1),
        ],
        axis=1,
    ).max(axis=1)
    limit = 5.0 * float(np.median(edges)) if max_edge is None else max_edge
    faces = faces[edges <= limit]
    # Counter-clockwise in x, y so every normal points up.
    p = xy[faces]
    cross = (p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1]) - (p[:, 1, 1] - p[:, 0, 1]) * (
        p[:, 2, 0] - p[:, 0, 0]
    )
    flip = cross < 0
    faces[flip] = faces[flip][:, [0, 2, 1]]
    return faces


@dataclass(frozen=True)
class Chunk:
    """One slice of a survey: `inner` is the part it owns, `outer` adds the margin its features need."""

    inner: tuple[float, float, float, float]
    outer: tuple[float, float, float, float]


def chunks(bounds: tuple[float, float, float, float], size: float, margin: float) -> Iterator[Chunk]:
    """Tile `bounds` (xmin, ymin, xmax, ymax) into equal tiles of at most `size` metres a side, each
    with `margin` of overlap (no sliver tiles at the far edge)."""
    xmin, ymin, xmax, ymax = bounds
    nx = max(1, int(np.ceil((xmax - xmin) / size)))
    ny = max(1, int(np.ceil((ymax - ymin) / size)))
    sx, sy = (xmax - xmin) / nx, (ymax - ymin) / ny
    for j in range(ny):
        for i in range(nx):
            x0, y0 = xmin + i * sx, ymin + j * sy
            x1 = xmax if i == nx - 1 else x0 + sx
            y1 = ymax if j == ny - 1 else y0 + sy
            yield Chunk((x0, y0, x1, y1), (x0 - margin, y0 - margin, x1 + margin, y1 + margin))


def in_bounds(xy: np.ndarray, bounds: tuple[float, float, float, float]) -> np.ndarray:
    """Boolean mask of points inside (xmin, ymin, xmax, ymax), edges included."""
    xmin, ymin, xmax, ymax = bounds
    return (xy[:, 0] >= xmin) & (xy[:, 0] <= xmax) & (xy[:, 1] >= ymin) & (xy[:, 1] <= ymax)
