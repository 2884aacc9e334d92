"""Scene geometry from the scene depth: a world-z height map (2.5-D, max z per x-y cell).

Why a height map rather than a 3-D mesh in python-fcl: the placement manoeuvre is a *vertical*
descent, so what must be free is the whole column above the object's footprint, and the highest
observed surface in each column is exactly that test. A 3-D check at the final pose alone would
accept a spot under a shelf board that no top-down descent can reach. It is also ~10x cheaper to
build than an FCL BVH of the same depth mesh (see scripts/bench_pipeline.py); the tests
cross-check its verdicts against python-fcl on the triangulated depth mesh.

Unknown cells (never observed) are NaN: refinement treats them as unsupported, the planner as free
(the clearance margin covers small gaps).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from .errors import InputError
from .geometry import RGBDFrame, depth_to_points_cam, transform_points


@dataclass(frozen=True)
class SceneModelConfig:
    cell_m: float = 0.01
    max_points: int = 100_000      # pick the depth stride to stay under this (~7 mm spacing at 2 m)
    max_range_m: float = 8.0
    edge_jump_m: float = 0.03      # drop pixels whose 3x3 depth range exceeds this + edge_jump_rel*d:
    edge_jump_rel: float = 0.03    # flying pixels at depth edges would fill the space between surfaces
    min_count: int = 1
    max_cells: int = 4_000_000     # ~20 m x 20 m at 1 cm


@dataclass(eq=False)
class HeightMap:
    """height[iy, ix] = highest observed z (world) in cell [x0 + ix*cell, x0 + (ix+1)*cell) x ..."""

    x0: float
    y0: float
    cell_m: float
    height: np.ndarray     # float32 (ny, nx), NaN = unknown
    count: np.ndarray      # int32 (ny, nx)
    _dilated: dict = field(default_factory=dict, repr=False)

    @property
    def shape(self) -> tuple[int, int]:
        return self.height.shape

    def cell_of(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        ix = np.floor((np.asarray(x) - self.x0) / self.cell_m).astype(np.int64)
        iy = np.floor((np.asarray(y) - self.y0) / self.cell_m).astype(np.int64)
        return ix, iy

    def cell_center(self, ix, iy) -> tuple[np.ndarray, np.ndarray]:
        return self.x0 + (np.asarray(ix) + 0.5) * self.cell_m, self.y0 + (np.asarray(iy) + 0.5) * self.cell_m

    def inside(self, ix, iy) -> np.ndarray:
        ny, nx = self.shape
        return (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)

    def height_at(self, x: float, y: float, radius_m: float = 0.0) -> float:
        """Highest observed z within radius_m of (x, y); NaN if nothing was observed there."""
        if radius_m <= 0:
            ix, iy = self.cell_of(x, y)
            return float(self.height[iy, ix]) if self.inside(ix, iy) else float("nan")
        return float(self.max_within(radius_m, np.array([x]), np.array([y]))[0])

    def max_within(self, radius_m: float, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Highest z within radius_m of each (x, y) (NaN where nothing observed). Cached per radius.

        Large radii work on a max-pooled copy (cells up to ~radius/6), dilated by one pooled cell
        more than needed: conservative, and far cheaper than a wide kernel at full resolution."""
        key = round(radius_m / self.cell_m)
        if key not in self._dilated:
            pool = max(1, key // 6)
            filled = np.where(np.isnan(self.height), -1e6, self.height).astype(np.float32)
            if pool > 1:
                ny, nx = filled.shape
                py, px = -ny % pool, -nx % pool
                filled = np.pad(filled, ((0, py), (0, px)), constant_values=-1e6)
                filled = filled.reshape(filled.shape[0] // pool, pool, filled.shape[1] // pool, pool).max(axis=(1, 3))
            r = int(np.ceil(key / pool)) + (1 if pool > 1 else 0)
            if r > 0:
                k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
                filled = cv2.dilate(filled, k, borderType=cv2.BORDER_CONSTANT, borderValue=-1e6)
            self._dilated[key] = (pool, filled)
        pool, d = self._dilated[key]
        ix, iy = self.cell_of(x, y)
        ins = self.inside(ix, iy)
        out = np.full(np.shape(x), np.nan)
        v = d[iy[ins] // pool, ix[ins] // pool]
        out[ins] = np.where(v < -1e5, np.nan, v)
        return out

    @property
    def bounds_xy(self) -> tuple[float, float, float, float]:
        ny, nx = self.shape
        return self.x0, self.y0, self.x0 + nx * self.cell_m, self.y0 + ny * self.cell_m


def filter_flying_pixels(depth_m: np.ndarray, jump_m: float, jump_rel: float) -> np.ndarray:
    """Valid-depth mask without pixels on depth discontinuities (and next to holes)."""
    d = np.nan_to_num(depth_m, nan=0.0).astype(np.float32)
    valid = d > 0
    big = np.where(valid, d, np.float32(1e4))
    k = np.ones((3, 3), np.uint8)
    dmax = cv2.dilate(d, k)
    dmin = cv2.erode(big, k)
    return valid & ((dmax - dmin) <= jump_m + jump_rel * d)


def build_scene_model(frame: RGBDFrame, cfg: SceneModelConfig = SceneModelConfig()) -> HeightMap:
    h, w = frame.depth_m.shape
    stride = max(1, int(np.ceil(np.sqrt(h * w / cfg.max_points))))
    keep = filter_flying_pixels(frame.depth_m, cfg.edge_jump_m, cfg.edge_jump_rel)
    keep &= frame.depth_m <= cfg.max_range_m
    p_cam, _ = depth_to_points_cam(frame.depth_m, frame.intrinsics, keep, stride=stride)
    if len(p_cam) < 10:
        raise InputError("scene.depth", "has fewer than 10 usable readings after removing edges and far points")
    p = transform_points(frame.T_world_cam, p_cam)
    c = cfg.cell_m
    lo = np.floor(p[:, :2].min(axis=0) / c) * c
    hi = p[:, :2].max(axis=0)
    n = np.ceil((hi - lo) / c).astype(int) + 1
    if n[0] * n[1] > cfg.max_cells:  # keep the part of the scene near the camera's footprint centre
        centre = np.median(p[:, :2], axis=0)
        half = np.sqrt(cfg.max_cells) * c / 2
        sel = np.all(np.abs(p[:, :2] - centre) < half, axis=1)
        p = p[sel]
        lo = np.floor(p[:, :2].min(axis=0) / c) * c
        n = np.ceil((p[:, :2].max(axis=0) - lo) / c).astype(int) + 1
    ix = ((p[:, 0] - lo[0]) / c).astype(np.int64)
    iy = ((p[:, 1] - lo[1]) / c).astype(np.int64)
    flat = iy * n[0] + ix
    height = np.full(n[0] * n[1], -np.inf, np.float32)
    np.maximum.at(height, flat, p[:, 2].astype(np.float32))
    count = np.bincount(flat, minlength=n[0] * n[1]).astype(np.int32)
    height[count < cfg.min_count] = np.nan
    height[~np.isfinite(height)] = np.nan
    return HeightMap(x0=float(lo[0]), y0=float(lo[1]), cell_m=c, height=height.reshape(n[1], n[0]),
                     count=count.reshape(n[1], n[0]))
