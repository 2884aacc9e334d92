"""The held object's geometry: its cloud from its own RGB-D view + mask, base points, alignment.

Base points C_base are the lowest points along *world* z (the object is placed top-down and keeps
its observed orientation, so "down" is world -z): everything within `base_band_m` of the object's
low end, where the low end is a low percentile rather than the minimum so a stray point below the
object cannot define it. Alignment is the translation that puts C_base's centroid (x, y) and the low
end (z) onto P_init.

Why not the centroid of C_base in x, y as well: a single view sees the object's bottom only along
its visible lower edge, so that centroid sits on the near side of the object, off by half its
depth. The centroid of the footprint (the convex hull of the cloud's x, y projection; for a box
seen from above, exactly its base) is the anchor that lands the object's base centre on P_init.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import open3d as o3d

from .errors import InputError
from .geometry import depth_to_points_cam, transform_points
from .task import ObjectObservation


@dataclass(frozen=True)
class ObjectConfig:
    erode_px: int = 2            # drop the mask's rim: flying pixels and background bleed live there
    voxel_m: float = 0.004
    outlier_neighbors: int = 16
    outlier_std: float = 2.0
    cluster_eps_m: float = 0.012
    base_percentile: float = 1.0
    base_band_m: float = 0.008
    max_points: int = 6000


@dataclass(frozen=True, eq=False)
class ObjectGeometry:
    p_world: np.ndarray        # (N, 3) the cleaned object cloud, in world, where it was observed
    base_idx: np.ndarray       # indices of C_base in p_world
    base_point_world: np.ndarray  # (3,) base centroid x, y at the low end z
    height_m: float

    @property
    def p_base_world(self) -> np.ndarray:
        return self.p_world[self.base_idx]

    def translation_to(self, p_init_world: np.ndarray) -> np.ndarray:
        """X_init: the translation that puts the base point onto p_init."""
        return np.asarray(p_init_world, float) - self.base_point_world


def object_geometry(obs: ObjectObservation, cfg: ObjectConfig = ObjectConfig()) -> ObjectGeometry:
    mask = obs.mask
    if cfg.erode_px > 0:
        eroded = cv2.erode(mask.astype(np.uint8), np.ones((2 * cfg.erode_px + 1,) * 2, np.uint8)) > 0
        if eroded.sum() >= 30:  # tiny masks keep their rim rather than vanish
            mask = eroded
    p_cam, _ = depth_to_points_cam(obs.frame.depth_m, obs.frame.intrinsics, mask)
    if len(p_cam) < 10:
        raise InputError("object.mask", f"only {len(p_cam)} depth readings inside the mask; need at least 10")
    p = transform_points(obs.frame.T_world_cam, p_cam)
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p))
    pc = pc.voxel_down_sample(cfg.voxel_m)
    if len(pc.points) > 3 * cfg.outlier_neighbors:
        pc, _ = pc.remove_statistical_outlier(nb_neighbors=cfg.outlier_neighbors, std_ratio=cfg.outlier_std)
    p = np.asarray(pc.points)
    # Mask bleed and flying pixels can form a second, sparse copy behind the object: keep the
    # largest spatially connected cluster (the object itself).
    if len(p) >= 20:
        labels = np.asarray(pc.cluster_dbscan(eps=cfg.cluster_eps_m, min_points=4))
        if labels.max() >= 0:
            p = p[labels == np.bincount(labels[labels >= 0]).argmax()]
    if len(p) > cfg.max_points:
        p = p[np.random.default_rng(0).choice(len(p), cfg.max_points, replace=False)]
    if len(p) < 4:
        raise InputError("object.depth", "the object cloud is empty after outlier removal; check mask and depth")
    z = p[:, 2]
    z_low = float(np.percentile(z, cfg.base_percentile))
    base_idx = np.nonzero(z <= z_low + cfg.base_band_m)[0]
    keep = z >= z_low - cfg.base_band_m  # points below the low end are strays
    if not keep.all():
        p = p[keep]
        base_idx = np.nonzero(p[:, 2] <= z_low + cfg.base_band_m)[0]
    base_xy = footprint_centroid(p[:, :2])
    base_point = np.array([base_xy[0], base_xy[1], z_low])
    return ObjectGeometry(p_world=p, base_idx=base_idx, base_point_world=base_point,
                          height_m=float(np.percentile(p[:, 2], 99.5) - z_low))


def footprint_centroid(p_xy: np.ndarray) -> np.ndarray:
    """Area centroid of the convex hull of 2-D points (falls back to the mean when degenerate)."""
    hull = cv2.convexHull(p_xy.astype(np.float32)).reshape(-1, 2).astype(np.float64)
    if len(hull) < 3:
        return p_xy.mean(axis=0)
    x, y = hull[:, 0], hull[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    area = cross.sum() / 2
    if abs(area) < 1e-10:
        return p_xy.mean(axis=0)
    return np.array([((x + xn) * cross).sum() / (6 * area), ((y + yn) * cross).sum() / (6 * area)])


def footprint_outline(p_object_world: np.ndarray, z_m: float, max_points: int = 24) -> list[list[float]]:
    """The object's outline seen from above where it rests (the convex hull of its cloud in x-y,
    at the height it rests on): what the page and the 3D view draw at P* with its yaw."""
    xy = np.ascontiguousarray(np.asarray(p_object_world, np.float32)[:, :2])
    hull = cv2.convexHull(xy).reshape(-1, 2)
    if len(hull) > max_points:
        hull = hull[np.linspace(0, len(hull) - 1, max_points).astype(int)]
    return [[round(float(x), 4), round(float(y), 4), round(z_m, 4)] for x, y in hull]
