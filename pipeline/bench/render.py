"""Synthetic RGB-D rendering of box-and-mesh scenes with open3d's RaycastingScene (CPU, headless).

A scene is a list of `Part`s (a legacy TriangleMesh in world coordinates + appearance). `render`
casts one ray per pixel of a pinhole camera and returns colour (Lambert shading of the part's
albedo, optional procedural texture) and z-depth in metres, plus per-pixel part ids for masks.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import open3d as o3d

from ..geometry import CameraIntrinsics, invert_pose

Texture = Callable[[np.ndarray], np.ndarray]  # world points (N, 3) -> albedo (N, 3) in 0..1


@dataclass
class Part:
    name: str
    mesh: o3d.geometry.TriangleMesh
    color: tuple[float, float, float]           # albedo 0..1
    texture: Texture | None = None
    tags: dict = field(default_factory=dict)     # e.g. {"role": "target", "interior": [...]}


def box(name: str, min_xyz, max_xyz, color, texture: Texture | None = None, **tags) -> Part:
    lo, hi = np.asarray(min_xyz, float), np.asarray(max_xyz, float)
    size = hi - lo
    m = o3d.geometry.TriangleMesh.create_box(*size)
    m.translate(lo)
    return Part(name, m, tuple(color), texture, dict(tags))


def cylinder(name: str, center_xy, z0: float, radius: float, height: float, color, **tags) -> Part:
    m = o3d.geometry.TriangleMesh.create_cylinder(radius=radius, height=height, resolution=24, split=1)
    m.translate((center_xy[0], center_xy[1], z0 + height / 2))
    return Part(name, m, tuple(color), None, dict(tags))


def open_bin(name: str, center_xy, z0: float, size_xy, height: float, wall: float, color, **tags) -> list[Part]:
    """A box open at the top: floor + four walls. Tag 'interior' = [xmin, ymin, xmax, ymax, z_floor]."""
    cx, cy = center_xy
    sx, sy = size_xy
    x0, x1, y0, y1 = cx - sx / 2, cx + sx / 2, cy - sy / 2, cy + sy / 2
    floor_top = z0 + wall
    interior = [x0 + wall, y0 + wall, x1 - wall, y1 - wall, floor_top]
    t = dict(tags, interior=interior, rim_z=z0 + height)
    return [
        box(f"{name}.floor", (x0, y0, z0), (x1, y1, floor_top), color, **t),
        box(f"{name}.wall_xmin", (x0, y0, z0), (x0 + wall, y1, z0 + height), color, **t),
        box(f"{name}.wall_xmax", (x1 - wall, y0, z0), (x1, y1, z0 + height), color, **t),
        box(f"{name}.wall_ymin", (x0, y0, z0), (x1, y0 + wall, z0 + height), color, **t),
        box(f"{name}.wall_ymax", (x0, y1 - wall, z0), (x1, y1, z0 + height), color, **t),
    ]


def checker(size_m: float, c0, c1) -> Texture:
    c0, c1 = np.asarray(c0, float), np.asarray(c1, float)

    def tex(p: np.ndarray) -> np.ndarray:
        k = (np.floor(p[:, 0] / size_m) + np.floor(p[:, 1] / size_m)).astype(int) % 2
        return np.where(k[:, None] == 0, c0, c1)
    return tex


@dataclass
class Render:
    color: np.ndarray      # uint8 HxWx3
    depth_m: np.ndarray    # float32 HxW, 0 = no hit
    part_id: np.ndarray    # int32 HxW, -1 = no hit
    normal_world: np.ndarray  # float32 HxWx3


class SceneRenderer:
    """Builds the raycasting scene once; render() from any number of cameras."""

    def __init__(self, parts: list[Part], light_dir=(0.3, -0.4, 1.0), ambient: float = 0.35,
                 background=(0.55, 0.6, 0.65)):
        self.parts = parts
        self.scene = o3d.t.geometry.RaycastingScene()
        self.geom_to_part: dict[int, int] = {}
        for i, p in enumerate(parts):
            p.mesh.compute_triangle_normals()
            gid = self.scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(p.mesh))
            self.geom_to_part[int(gid)] = i
        ld = np.asarray(light_dir, float)
        self.light_dir = ld / np.linalg.norm(ld)
        self.ambient = ambient
        self.background = np.asarray(background, float)

    def cast(self, intr: CameraIntrinsics, T_world_cam: np.ndarray):
        """(open3d's cast_rays answer, the pinhole rays) of the camera at T_world_cam."""
        rays = self.scene.create_rays_pinhole(
            intrinsic_matrix=o3d.core.Tensor(intr.K, dtype=o3d.core.Dtype.Float64),
            extrinsic_matrix=o3d.core.Tensor(invert_pose(T_world_cam), dtype=o3d.core.Dtype.Float64),
            width_px=intr.width, height_px=intr.height)
        return self.scene.cast_rays(rays), rays

    def part_lut(self, fill: int, dtype=np.int32) -> np.ndarray:
        """geometry id -> part index, `fill` for ids of no part (look up with clipped ids)."""
        lut = np.full(max(self.geom_to_part) + 2, fill, dtype)
        for g, i in self.geom_to_part.items():
            lut[g] = i
        return lut

    def render(self, intr: CameraIntrinsics, T_world_cam: np.ndarray) -> Render:
        ans, rays = self.cast(intr, T_world_cam)
        t_hit = ans["t_hit"].numpy()
        gids = ans["geometry_ids"].numpy().astype(np.int64)
        normals = ans["primitive_normals"].numpy()
        r = rays.numpy()
        hit = np.isfinite(t_hit)
        # Ray directions from create_rays_pinhole are not unit: depth along the optical axis is
        # t_hit times the direction's component on the camera z axis.
        z_axis = T_world_cam[:3, 2]
        depth = np.where(hit, t_hit * (r[..., 3:6] @ z_axis), 0.0).astype(np.float32)
        points = r[..., :3] + r[..., 3:6] * np.where(hit, t_hit, 0.0)[..., None]
        part_id = np.full(t_hit.shape, -1, np.int32)
        lut = self.part_lut(-1)
        part_id[hit] = lut[np.clip(gids[hit], 0, len(lut) - 1)]
        albedo = np.tile(self.background, (*t_hit.shape, 1))
        for i, p in enumerate(self.parts):
            sel = part_id == i
            if not sel.any():
                continue
            albedo[sel] = p.texture(points[sel]) if p.texture is not None else np.asarray(p.color)
        # Lambert with normals facing the camera (box faces seen from inside the bin)
        n = normals.copy()
        view = -r[..., 3:6]
        flip = (n * view).sum(-1) < 0
        n[flip] *= -1
        lam = np.clip(n @ self.light_dir, 0, 1)
        shade = np.where(hit, self.ambient + (1 - self.ambient) * lam, 1.0)
        color = np.clip(albedo * shade[..., None] * 255.0, 0, 255).astype(np.uint8)
        return Render(color=color, depth_m=depth, part_id=part_id, normal_world=n.astype(np.float32))
