"""CPU ray casting of a SurfaceMesh with embree (via embreex, trimesh's backend): one set of primary
rays gives both the image view (shaded vertex colors) and the label view (the label mesh's grey
level), so image and mask are pixel-aligned by construction."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh

from .camera import Camera
from .mesh import SurfaceMesh
from .sampling import bilinear
from .terrain import MATERIAL_IDS, TEXTURE_AMPLITUDE, WATER_MATERIALS
from .texture_bank import GroundTexture

SKY = np.array([0.78, 0.80, 0.83], dtype=np.float32)
LUMA = np.array([0.2989, 0.5870, 0.1140], dtype=np.float32)  # the weights tf.image.rgb_to_grayscale uses
TEXTURE_TILE_M = (1.7, 13.0)  # periods of the fine and coarse detail textures
GLINT_TILE_M = (5.3, 37.0)  # periods of the sun-glint texture (1 cm texels) and of its patchiness
WATER_IDS = np.array([MATERIAL_IDS[m] for m in WATER_MATERIALS])


@dataclass(frozen=True)
class Lighting:
    """Sun direction and how much light is ambient; shadows are cast with one shadow ray per
    `shadow_stride`^2 pixels (then interpolated: soft edges)."""

    sun_elevation_deg: float = 55.0
    sun_azimuth_deg: float = 135.0
    ambient: float = 0.35
    shadows: bool = True
    shadow_stride: int = 2
    glints: float = 0.0  # sun glints on water, 0 (none) .. 1 (a sparkling surface)

    def sun(self) -> np.ndarray:
        el, az = np.radians(self.sun_elevation_deg), np.radians(self.sun_azimuth_deg)
        return np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])


@dataclass
class View:
    """A rendered view: linear RGB in [0, 1], label level in [0, 1] (0 where nothing was hit)."""

    color: np.ndarray
    safety: np.ndarray
    hit: np.ndarray
    depth: np.ndarray

    def mask(self, safe_level: float = 0.5) -> np.ndarray:
        """8-bit mask: 255 safe, 0 unsafe (missed rays are outside the survey: unsafe)."""
        return np.where(self.hit & (self.safety > safe_level), 255, 0).astype(np.uint8)

    def gray(self) -> np.ndarray:
        """Luma in [0, 1] with the weights tf.image.rgb_to_grayscale uses."""
        return self.color @ LUMA


class Renderer:
    """Holds one embree scene for a mesh; build once, render many views (the expensive part is here)."""

    def __init__(
        self, mesh: SurfaceMesh, texture_seed: int = 0, ground: dict[int, GroundTexture] | None = None
    ) -> None:
        """`ground`: material id -> a real detail texture worn instead of the fine noise (texture_bank)."""
        if mesh.safety is None:
            raise ValueError("mesh has no safety label: run labels.label_mesh first")
        self.mesh = mesh
        self._scene = rtcore_scene.EmbreeScene()
        TriangleMesh(self._scene, mesh.vertices[mesh.faces].astype(np.float32))
        self._normals = mesh.face_normals().astype(np.float32)
        self._colors = mesh.colors.astype(np.float32)
        self._faces = mesh.faces.astype(np.int32)
        self._safety = mesh.safety.astype(np.float32)
        rng = np.random.default_rng(texture_seed)
        self._textures = [_tile_texture(rng, 256) for _ in TEXTURE_TILE_M]
        self._glint = _tile_texture(np.random.default_rng([texture_seed, 99]), 512)
        self._ground = dict(ground or {})
        self._rays: dict[tuple, np.ndarray] = {}
        self._top = float(mesh.vertices[:, 2].max()) + 100.0
        # embree builds its BVH on the first query: do it now, before any fork to worker processes.
        self.cast(np.zeros((1, 3)), np.array([[0.0, 0.0, -1.0]]))

    def _camera_rays(self, camera: Camera) -> np.ndarray:
        """World ray directions; the camera-frame grid is cached per intrinsics."""
        key = (camera.width, camera.height, camera.fx, camera.fy, camera.cx, camera.cy)
        if key not in self._rays:
            frame = Camera(*key, position=np.zeros(3), rotation=np.eye(3))
            self._rays = {key: frame.pixel_rays()}
        return _rotate(self._rays[key], camera.rotation)

    def cast(self, origins: np.ndarray, dirs: np.ndarray) -> dict[str, np.ndarray]:
        """First hits: primID (-1 for a miss), barycentric u, v and distance tfar."""
        return self._scene.run(
            np.ascontiguousarray(origins, dtype=np.float32),
            np.ascontiguousarray(dirs, dtype=np.float32),
            output=1,
        )

    def occluded(self, origins: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        """True where a ray hits anything."""
        res = self._scene.run(
            np.ascontiguousarray(origins, dtype=np.float32),
            np.ascontiguousarray(dirs, dtype=np.float32),
            query="OCCLUDED",
        )
        return np.asarray(res) != -1

    def surface_at(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Topmost surface height (NaN where outside) and smoothed label at points (x, y)."""
        xy = np.atleast_2d(np.asarray(xy, dtype=float))
        top = self._top
        origins = np.column_stack([xy, np.full(len(xy), top)])
        dirs = np.tile([0.0, 0.0, -1.0], (len(xy), 1))
        hits = self.cast(origins, dirs)
        z = np.where(hits["primID"] >= 0, top - hits["tfar"], np.nan)
        return z, self._interp(self._safety, self.mesh.faces[np.maximum(hits["primID"], 0)], hits)

    @staticmethod
    def _interp(values: np.ndarray, f: np.ndarray, hits: dict[str, np.ndarray]) -> np.ndarray:
        """Barycentric interpolation of per-vertex `values` over hit faces `f` (0 for misses)."""
        u, v = hits["u"], hits["v"]
        if values.ndim == 2:
            u, v = u[:, None], v[:, None]
        out = (1 - u - v) * values[f[:, 0]] + u * values[f[:, 1]] + v * values[f[:, 2]]
        miss = hits["primID"] < 0
        out[miss] = 0.0
        return out

    def render(self, camera: Camera, light: Lighting) -> View:
        """Cast one ray per pixel; shade the hit triangle's colors and read its label level."""
        h, w = camera.height, camera.width
        dirs = self._camera_rays(camera)
        origins = np.broadcast_to(camera.position, dirs.shape)
        hits = self.cast(origins, dirs)
        hit = hits["primID"] >= 0
        prim = np.maximum(hits["primID"], 0)
        faces = self._faces[prim]
        t = np.where(hit, hits["tfar"], 0.0).astype(np.float32)
        points = camera.position.astype(np.float32) + dirs * t[:, None]
        normals = self._normals[prim]
        normals *= np.where((normals * dirs).sum(axis=1) > 0, -1.0, 1.0)[:, None].astype(np.float32)
        albedo = self._interp(self._colors, faces, hits) * self._detail(points, faces)[:, None]
        sun = light.sun().astype(np.float32)
        diffuse = np.clip(normals[:, 0] * sun[0] + normals[:, 1] * sun[1] + normals[:, 2] * sun[2], 0.0, None)
        if light.shadows:
            diffuse *= self._visibility(points, normals, sun, hit, (h, w), light.shadow_stride)
        color = albedo * (light.ambient + (1.0 - light.ambient) * diffuse)[:, None]
        if light.glints > 0:
            color += self._glints(points, faces, hit, light.glints)[:, None]
        color = np.where(hit[:, None], color, SKY)
        return View(
            color=np.clip(color, 0.0, 1.0).reshape(h, w, 3).astype(np.float32),
            safety=self._interp(self._safety, faces, hits).reshape(h, w),
            hit=hit.reshape(h, w),
            depth=np.where(hit, hits["tfar"], np.inf).reshape(h, w),
        )

    def _detail(self, points: np.ndarray, faces: np.ndarray) -> np.ndarray:
        """World-anchored texture (multiplicative) for procedural materials; 1 for survey colors."""
        mat = self.mesh.material[faces[:, 0]]
        amp = np.where(mat >= 0, TEXTURE_AMPLITUDE[np.maximum(mat, 0)], 0.0)
        textures = zip(self._textures, TEXTURE_TILE_M, strict=True)
        fine, coarse = (_tiled(tex, points[:, :2] / period) for tex, period in textures)
        out = 1.0 + amp * (fine + coarse) * 0.5
        # ground materials wear a real texture instead of the fine noise (the coarse one stays)
        for mid, real in self._ground.items():
            sel = np.flatnonzero(mat == mid)
            if len(sel):
                xy = points[sel, :2] / real.metres_per_texel
                real_fine = bilinear(real.detail, xy[:, 0], -xy[:, 1], wrap=True)
                out[sel] = 1.0 + amp[sel] * coarse[sel] * 0.5 + real_fine
        return out

    def _glints(self, points: np.ndarray, faces: np.ndarray, hit: np.ndarray, amount: float) -> np.ndarray:
        """Specular sparkles on water (added light): the brightest texels of a fine world-anchored
        texture, more of them the larger `amount`; 0 off water."""
        water = hit & np.isin(self.mesh.material[faces[:, 0]], WATER_IDS)
        out = np.zeros(len(points), dtype=np.float32)
        if not water.any():
            return out
        n = self._glint.shape[0]
        fine, patches = (
            self._glint[ij[:, 1], ij[:, 0]]
            for ij in (np.floor(points[water, :2] / p * n).astype(np.int64) % n for p in GLINT_TILE_M)
        )
        threshold = 0.95 - 0.55 * float(np.clip(amount, 0.0, 1.0)) - 0.5 * patches  # ripple patches
        out[water] = np.clip((fine - threshold) * 4.0, 0.0, 1.0)
        return out

    def _visibility(
        self,
        points: np.ndarray,
        normals: np.ndarray,
        sun: np.ndarray,
        hit: np.ndarray,
        shape: tuple[int, int],
        stride: int,
    ) -> np.ndarray:
        """Sun visibility per pixel from a strided grid of shadow rays, bilinearly upsampled."""
        h, w = shape
        sub = np.zeros((h, w), dtype=bool)
        sub[::stride, ::stride] = True
        sel = sub.ravel() & hit
        vis = np.ones(h * w, dtype=np.float32)
        origins = points[sel] + normals[sel] * 0.03
        vis[sel] = ~self.occluded(origins, np.broadcast_to(sun, origins.shape))
        small = vis.reshape(h, w)[::stride, ::stride]
        return cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR).ravel()


def _rotate(vectors: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """`vectors @ rotation.T` for (N, 3) float32, without BLAS (its threads spin on a busy machine)."""
    r = rotation.astype(np.float32)
    out = vectors[:, 0:1] * r[:, 0]
    out += vectors[:, 1:2] * r[:, 1]
    out += vectors[:, 2:3] * r[:, 2]
    return out


def _tiled(tex: np.ndarray, tiles: np.ndarray) -> np.ndarray:
    """Nearest texel of a square tiling texture at positions measured in tiles (x, y)."""
    n = tex.shape[0]
    ij = np.floor(tiles * n).astype(np.int64) % n
    return tex[ij[:, 1], ij[:, 0]]


def _tile_texture(rng: np.random.Generator, n: int) -> np.ndarray:
    """Tileable zero-mean noise in about [-1, 1] (blurred white noise on a torus)."""
    white = rng.standard_normal((n, n)).astype(np.float32)
    tex = cv2.GaussianBlur(np.tile(white, (3, 3)), (0, 0), 1.2)[n : 2 * n, n : 2 * n]
    return tex / (3.0 * tex.std())
