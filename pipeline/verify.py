"""Did the object land where it was planned? Pure: two RGB-D views in, the placed object out.

The check compares the scene before the flight (the job's scene) with a capture after it, in the
world frame, near P*: a median-height map per `cell_m` cell of each view inside `radius_m` of P*,
and the cells that rose by more than `min_rise_m` are what changed. Their largest connected
patch near P* is the placed object; where it rests (`p_seen_world`, comparable with P*, the
planned base point) is its footprint centre on the surface it covers (as the before-view saw it;
its top less its height where that view saw nothing). The centre is the midpoint of the trimmed
x/y extent of the patch's risen *points*, not the cells' centroid: every point of an object with
vertical sides lies over its footprint (the top seen whole, the near side on its edge), so their
extent is the footprint's, while the centroid leaned 1-1.3 cm towards the camera at 2.5 m (the side
face's cells count, the opening eats an uneven rim). Working in the world frame, the two views need
not share a pose; whatever stood there before (a first object, the bin's walls) is in both and does
not count.

Cells the before-view never saw (behind a wall, outside its image) are compared with the surface
at P* instead, so an object in a spot the scene camera saw only obliquely is still found.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import RGBDFrame, depth_to_points_cam, transform_points


@dataclass(frozen=True)
class VerifyConfig:
    radius_m: float = 0.20       # search around P* (refinement moves it at most 15 cm)
    cell_m: float = 0.01
    min_rise_m: float = 0.012    # above the stereo noise at ~2 m, below a 3.5 cm battery
    min_cells: int = 6           # a 5x8 cm object is ~40 cells (~18 once opened); a few noisy cells are not it
    min_points: int = 2          # readings a cell needs to count
    min_opened_cells: int = 25   # fewer left by the opening: it ate the object, use the patch unopened
    min_raw_cells: int = 16      # ... if that has 40 % of a 5x8 cm footprint (noise and rims have a few)
    stride: int = 1              # every pixel: at stride 2 the cells at 2 m get too few readings (1.0-1.5 cm off)
    extent_trim_pct: float = 2.0  # each end of the points' extent: a stray reading does not stretch it
    min_extent_points: int = 30   # fewer risen points: the cells' centroid instead


@dataclass(frozen=True, eq=False)
class Verification:
    seen: bool
    p_seen_world: np.ndarray | None
    error_m: float | None
    message: str
    n_cells: int = 0
    rise_m: float | None = None  # the patch's height above what was there before

    def to_json(self) -> dict:
        r = None if self.p_seen_world is None else [round(float(x), 4) for x in self.p_seen_world]
        return {"seen": self.seen, "p_seen_world": r, "error_m": None if self.error_m is None else round(self.error_m, 4),
                "message": self.message, "n_cells": self.n_cells,
                "rise_m": None if self.rise_m is None else round(self.rise_m, 4)}


def world_points(frame: RGBDFrame, stride: int = 1) -> np.ndarray:
    p_cam, _ = depth_to_points_cam(frame.depth_m, frame.intrinsics, stride=stride)
    return transform_points(frame.T_world_cam, p_cam)


def _cells(p_world: np.ndarray, center_xy, radius_m: float, cell_m: float):
    """Each point's (column, row) cell of the square around center_xy, and which are inside it."""
    n = int(np.ceil(2 * radius_m / cell_m))
    ij = np.floor((p_world[:, :2] - (np.asarray(center_xy, float) - radius_m)) / cell_m).astype(np.int64)
    return ij, np.all((ij >= 0) & (ij < n), axis=1)


def median_height_map(p_world: np.ndarray, center_xy, radius_m: float, cell_m: float,
                      min_points: int = 2) -> np.ndarray:
    """(n, n) median z per cell of the square around center_xy (NaN: fewer than min_points)."""
    n = int(np.ceil(2 * radius_m / cell_m))
    ij, ok = _cells(p_world, center_xy, radius_m, cell_m)
    ij, z = ij[ok], p_world[ok, 2]
    out = np.full((n, n), np.nan)
    if not len(z):
        return out
    cell = ij[:, 1] * n + ij[:, 0]            # row = y, column = x
    order = np.lexsort((z, cell))
    cell, z = cell[order], z[order]
    uniq, start, count = np.unique(cell, return_index=True, return_counts=True)
    keep = count >= min_points
    med = z[start[keep] + count[keep] // 2]
    out.flat[uniq[keep]] = med
    return out


def find_placed(before: RGBDFrame, after: RGBDFrame, p_star_world, object_height_m: float,
                cfg: VerifyConfig = VerifyConfig()) -> Verification:
    """The placed object as what rose near P* from `before` to `after` (see the module doc)."""
    import cv2
    p_star = np.asarray(p_star_world, float)
    c = p_star[:2]
    h_before = median_height_map(world_points(before, cfg.stride), c, cfg.radius_m, cfg.cell_m, cfg.min_points)
    p_after = world_points(after, cfg.stride)
    h_after = median_height_map(p_after, c, cfg.radius_m, cfg.cell_m, cfg.min_points)
    if np.isfinite(h_after).sum() < cfg.min_cells:
        return Verification(False, None, None, f"not seen: the capture after the flight has no depth within "
                                               f"{cfg.radius_m * 100:.0f} cm of P* (out of view or occluded); "
                                               "look at the kept capture")
    ref = np.where(np.isfinite(h_before), h_before, p_star[2])
    rise = h_after - ref
    changed = (np.isfinite(h_after) & (rise > cfg.min_rise_m)).astype(np.uint8)
    # opened with a 3x3 cell: the rims of what stood there before, seen from two viewpoints, differ
    # by a cell or two (a side face in one view, the top in the other) and must not join the object.
    # Far away (~2.6 m) the cells are sparse and opening leaves a fragment: then the patch as found.
    centers = (np.arange(changed.shape[0]) + 0.5) * cfg.cell_m + (c - cfg.radius_m)[:, None]   # x per column, y per row
    best = _nearest_patch(cv2.morphologyEx(changed, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8)), centers, c, cfg.min_cells)
    if best is None or len(best[0]) < cfg.min_opened_cells:
        best = _nearest_patch(changed, centers, c, cfg.min_raw_cells) or best
    if best is None:
        return Verification(False, None, None, f"not seen: nothing rose by more than {cfg.min_rise_m * 100:.1f} cm "
                                               f"within {cfg.radius_m * 100:.0f} cm of P* between the scene and the "
                                               "capture after the flight; look at the kept capture")
    rows, cols, xy = best
    xy = _extent_centre(p_after, changed, rows, cols, ref, c, cfg, fallback_xy=xy)
    under = h_before[rows, cols]
    under = under[np.isfinite(under)]
    if len(under) >= cfg.min_cells // 2:   # it rests on what was there before: the surface under its footprint
        z = float(np.median(under))
    else:                                  # never seen before: its top less its height (the object view's, ~5 mm short)
        z = float(np.percentile(h_after[rows, cols], 75)) - float(object_height_m)
    p_seen = np.array([xy[0], xy[1], z])
    err = float(np.linalg.norm(p_seen - p_star))
    return Verification(True, p_seen, err, f"placed object seen {err * 100:.1f} cm from P*", n_cells=len(rows),
                        rise_m=float(np.median(rise[rows, cols])))


def _extent_centre(p_after, changed, rows, cols, ref, c, cfg: VerifyConfig, fallback_xy):
    """The midpoint of the trimmed x/y extent of the risen points over the patch, grown back by
    two cells into the changed cells (what the opening took off its edges); fallback_xy (the
    cells' centroid) when too few points are there."""
    import cv2
    patch = np.zeros_like(changed)
    patch[rows, cols] = 1
    patch = cv2.dilate(patch, np.ones((5, 5), np.uint8)) & changed
    ij, ok = _cells(p_after, c, cfg.radius_m, cfg.cell_m)
    p, ij = p_after[ok], ij[ok]
    col, row = ij[:, 0], ij[:, 1]
    sel = patch[row, col].astype(bool) & (p[:, 2] > ref[row, col] + cfg.min_rise_m)
    if sel.sum() < cfg.min_extent_points:
        return fallback_xy
    lo, hi = np.percentile(p[sel, :2], [cfg.extent_trim_pct, 100 - cfg.extent_trim_pct], axis=0)
    return (lo + hi) / 2


def _nearest_patch(mask: np.ndarray, centers, c, min_cells: int):
    """(rows, cols, centroid xy) of the 8-connected patch of `mask` nearest to c, or None."""
    import cv2
    n_lab, lab = cv2.connectedComponents(mask, connectivity=8)
    best, best_d = None, np.inf
    for k in range(1, n_lab):
        rows, cols = np.nonzero(lab == k)
        if len(rows) < min_cells:
            continue
        xy = np.array([centers[0][cols].mean(), centers[1][rows].mean()])
        d = float(np.linalg.norm(xy - c))
        if d < best_d:
            best, best_d = (rows, cols, xy), d
    return best
