"""The scene layer: the scene depth as a coloured cloud, the scene camera's frustum with its
picture, and the planner's height map as columns (hidden until asked for), plus the prepared
arrays a click is ray-cast against."""
from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..phases import COLOURS
from .camera import frame_camera

if TYPE_CHECKING:
    import viser

    from pipeline.geometry import RGBDFrame
    from pipeline.scene_model import HeightMap

FRUSTUM_IMAGE_WIDTH_PX = 480     # the frustum's picture needs no full resolution
MAX_COLLISION_CELLS = 20_000


@dataclass
class PreparedScene:
    """A scene's arrays, kept while cached (not re-computed or re-sent while shown)."""
    scene_id: str
    frame: Any
    p_world: np.ndarray             # the drawn cloud (float32, world)
    grid_stride: int
    grid_valid: np.ndarray          # (h', w') bool, the sampled pixels kept
    grid_p_world: np.ndarray        # (h', w', 3) float32
    camera_from: np.ndarray
    look_at: np.ndarray
    n_collision_cells: int = 0
    raycaster: Any = None           # open3d RaycastingScene, built on first use
    n_triangles: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)

    def _build_raycaster(self):
        import open3d as o3d

        g, ok = self.grid_p_world, self.grid_valid
        hh, ww = ok.shape
        idx = np.arange(hh * ww, dtype=np.int64).reshape(hh, ww)
        a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, :-1], idx[1:, 1:]
        qa, qb, qc, qd = ok[:-1, :-1], ok[:-1, 1:], ok[1:, :-1], ok[1:, 1:]
        # two triangles per grid quad, only between kept (non-edge) samples: no skins spanning
        # depth discontinuities
        t1 = np.stack([a, c, b], -1)[qa & qc & qb]
        t2 = np.stack([b, c, d], -1)[qb & qc & qd]
        tri = np.concatenate([t1, t2]).astype(np.uint32)
        rc = o3d.t.geometry.RaycastingScene()
        if len(tri):
            rc.add_triangles(o3d.core.Tensor(g.reshape(-1, 3).astype(np.float32)), o3d.core.Tensor(tri))
        self.raycaster, self.n_triangles = rc, int(len(tri))

    def cast(self, o: np.ndarray, d: np.ndarray) -> np.ndarray | None:
        """First hit of the unit ray (o, d) on the triangulated depth, or None."""
        import open3d as o3d
        with self.lock:
            if self.raycaster is None:
                self._build_raycaster()
        if self.n_triangles == 0:
            return None
        ans = self.raycaster.cast_rays(o3d.core.Tensor(np.concatenate([o, d])[None].astype(np.float32)))
        t = float(ans["t_hit"].numpy()[0])
        return o + t * d if np.isfinite(t) else None


def prepare_scene(scene_id: str, frame: "RGBDFrame", max_points: int) -> PreparedScene:
    from pipeline.geometry import back_project, transform_points
    from pipeline.scene_model import filter_flying_pixels

    h, w = frame.depth_m.shape
    n_valid = int(np.count_nonzero(np.isfinite(frame.depth_m) & (frame.depth_m > 0)))
    stride = max(1, int(math.ceil(math.sqrt(max(n_valid, 1) / max_points))))
    keep = filter_flying_pixels(frame.depth_m, 0.03, 0.03)[::stride, ::stride]
    d = frame.depth_m[::stride, ::stride]
    vv, uu = np.mgrid[0:h:stride, 0:w:stride]
    p_cam = back_project(uu.ravel(), vv.ravel(), np.nan_to_num(d, nan=0.0).ravel(), frame.intrinsics)
    grid = transform_points(frame.T_world_cam, p_cam).reshape(d.shape + (3,)).astype(np.float32)
    p = grid[keep]
    dm = d[keep]
    dist = float(np.median(dm)) if dm.size else 2.0
    target = frame.T_world_cam[:3, 3] + frame.T_world_cam[:3, 2] * dist
    eye, look = frame_camera(frame.T_world_cam, np.stack([target]), radius_m=0.55 * dist)
    return PreparedScene(scene_id=scene_id, frame=frame, p_world=p, grid_stride=stride, grid_valid=keep,
                         grid_p_world=grid, camera_from=eye, look_at=look)


@dataclass
class SceneLayer:
    """The viser handles of the shown scene (/scene/...)."""
    root: "viser.FrameHandle"
    cloud: "viser.PointCloudHandle"
    camera: "viser.CameraFrustumHandle"
    camera_label: "viser.LabelHandle"
    collision: "viser.BatchedMeshHandle | None"

    def nodes(self) -> dict[str, Any]:
        out = {"/scene": self.root, "/scene/cloud": self.cloud, "/scene/camera": self.camera,
               "/scene/camera/label": self.camera_label}
        if self.collision is not None:
            out["/scene/collision"] = self.collision
        return out

    def show_collision(self, on: bool) -> None:
        if self.collision is not None:
            self.collision.visible = on
            self.cloud.visible = not on   # the columns would hide inside the cloud otherwise


def draw_scene(scene: "viser.SceneApi", sc: PreparedScene, scene_model: "HeightMap") -> SceneLayer:
    """Draw a prepared scene (inside the caller's atomic block)."""
    from viser import transforms as tf

    frame = sc.frame
    cols = frame.color[::sc.grid_stride, ::sc.grid_stride][sc.grid_valid]
    f = frame.intrinsics
    # point size ~1.6x the sample spacing at the median depth: a closed surface, not dust
    spacing = float(np.median(frame.depth_m[np.isfinite(frame.depth_m) & (frame.depth_m > 0)])) * sc.grid_stride / f.fx
    root = scene.add_frame("/scene", show_axes=False)
    cloud = scene.add_point_cloud("/scene/cloud", sc.p_world, cols, point_size=max(1.6 * spacing, 0.002),
                                  precision="float32", point_shape="square", point_shading="flat")
    img = frame.color
    if img.shape[1] > FRUSTUM_IMAGE_WIDTH_PX:
        import cv2
        k = FRUSTUM_IMAGE_WIDTH_PX / img.shape[1]
        img = cv2.resize(img, (FRUSTUM_IMAGE_WIDTH_PX, max(1, round(img.shape[0] * k))), interpolation=cv2.INTER_AREA)
    T = frame.T_world_cam
    camera = scene.add_camera_frustum(
        "/scene/camera", fov=2 * math.atan2(f.height / 2, f.fy), aspect=f.width / f.height, scale=0.10, image=img,
        jpeg_quality=80, color=COLOURS["frustum"], thickness=2.0, thickness_units="screen",
        wxyz=tf.SO3.from_matrix(T[:3, :3]).wxyz, position=T[:3, 3])
    label = scene.add_label("/scene/camera/label", "scene camera", position=(0.0, -0.02, 0.0), anchor="bottom-center",
                            font_screen_scale=0.8)
    collision, sc.n_collision_cells = _add_collision(scene, scene_model)
    return SceneLayer(root=root, cloud=cloud, camera=camera, camera_label=label, collision=collision)


def _height_colours(z: np.ndarray) -> np.ndarray:
    """Low = blue-grey, high = warm: a 3-stop ramp, so the columns read as a height map."""
    lo, hi = np.nanpercentile(z, 2), np.nanpercentile(z, 98)
    t = np.clip((z - lo) / max(hi - lo, 1e-6), 0, 1)[:, None]
    a, b, c = np.array([70, 90, 160.0]), np.array([120, 200, 140.0]), np.array([250, 200, 80.0])
    return np.where(t < 0.5, a + (b - a) * (t / 0.5), b + (c - b) * ((t - 0.5) / 0.5)).astype(np.uint8)


def _add_collision(scene: "viser.SceneApi", hm: "HeightMap", max_cells: int = MAX_COLLISION_CELLS):
    """The height map as one column per (pooled) cell, from the lowest surface up to the cell's
    height: what the planner's vertical-clearance checks see. Pooled with max (conservative).
    Returns (handle or None, number of columns)."""
    hgt = hm.height
    n_known = int(np.count_nonzero(np.isfinite(hgt)))
    pool = max(1, int(math.ceil(math.sqrt(max(n_known, 1) / max_cells))))
    ny, nx = hgt.shape
    filled = np.where(np.isfinite(hgt), hgt, -np.inf)
    filled = np.pad(filled, ((0, -ny % pool), (0, -nx % pool)), constant_values=-np.inf)
    pooled = filled.reshape(filled.shape[0] // pool, pool, filled.shape[1] // pool, pool).max(axis=(1, 3))
    iy, ix = np.nonzero(np.isfinite(pooled))
    if len(iy) == 0:
        return None, 0
    z = pooled[iy, ix].astype(np.float64)
    cell = hm.cell_m * pool
    z0 = float(np.min(z)) - 0.01
    centres = np.stack([hm.x0 + (ix + 0.5) * cell, hm.y0 + (iy + 0.5) * cell, np.full(len(z), z0)], axis=1)
    scales = np.stack([np.full(len(z), cell), np.full(len(z), cell), np.maximum(z - z0, 1e-3)], axis=1)
    v = np.array([[x, y, zz] for zz in (0.0, 1.0) for y in (-0.5, 0.5) for x in (-0.5, 0.5)], np.float32)
    faces = np.array([[0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6], [0, 1, 4], [1, 5, 4],
                      [2, 6, 3], [3, 6, 7], [0, 4, 2], [2, 4, 6], [1, 3, 5], [3, 7, 5]], np.uint32)
    wxyz = np.tile(np.array([1.0, 0, 0, 0], np.float32), (len(z), 1))
    h = scene.add_batched_meshes_simple(
        "/scene/collision", v, faces, batched_wxyzs=wxyz, batched_positions=centres.astype(np.float32),
        batched_scales=scales.astype(np.float32), batched_colors=_height_colours(z), opacity=0.85,
        flat_shading=True, lod="off", cast_shadow=False, receive_shadow=False, visible=False)
    return h, int(len(z))
