"""A polygon geofence (a room's floor plan with a floor and a ceiling), beside safety.Geofence's box.

Both answer `outside(points)` and `describe()` and carry the bounding box as `min_world` / `max_world`
(an abort climb clamps to `max_world[2]`). Pure; no I/O.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def _cross2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def segments_cross(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray) -> np.ndarray:
    """(N,M) mask: segment i of a (a0[i]->a1[i]) properly crosses segment j of b (2D). Touching
    endpoints do not count: a path along a wall stays inside."""
    a0, a1 = a0[:, None, :], a1[:, None, :]
    b0, b1 = b0[None, :, :], b1[None, :, :]
    da, db = a1 - a0, b1 - b0
    d1 = _cross2(db, a0 - b0)
    d2 = _cross2(db, a1 - b0)
    d3 = _cross2(da, b0 - a0)
    d4 = _cross2(da, b1 - a0)
    return (d1 * d2 < 0) & (d3 * d4 < 0)


def polygon_problem(xy: np.ndarray) -> str | None:
    """Why these vertices are not a usable fence outline, or None."""
    if xy.ndim != 2 or xy.shape[1] != 2 or len(xy) < 3:
        return "needs at least 3 [x, y] vertices"
    if not np.all(np.isfinite(xy)):
        return "vertices must be finite numbers"
    e0, e1 = xy, np.roll(xy, -1, axis=0)
    n = len(xy)
    cross = segments_cross(e0, e1, e0, e1)
    # neighbouring edges share a vertex (never a proper crossing); any other crossing is a self-intersection
    i, j = np.nonzero(np.triu(cross, 1))
    if i.size:
        return f"the outline crosses itself (edges {int(i[0])} and {int(j[0])} of {n})"
    if abs(0.5 * float(np.sum(_cross2(e0, e1)))) < 1e-6:
        return "the outline encloses no area"
    return None


@dataclass(frozen=True)
class PolygonGeofence:
    """A simple polygon in world x/y (metres, either winding), extruded from floor_m to ceiling_m
    (world z). Points on the boundary are inside."""

    polygon_xy: tuple[tuple[float, float], ...]
    floor_m: float
    ceiling_m: float

    def __post_init__(self) -> None:
        xy = np.asarray(self.polygon_xy, float)
        why = polygon_problem(xy)
        if why:
            raise ValueError(f"geofence polygon: {why}")
        if not self.floor_m < self.ceiling_m:
            raise ValueError(f"geofence: floor {self.floor_m} must be below ceiling {self.ceiling_m}")

    @property
    def min_world(self) -> tuple[float, float, float]:
        lo = np.min(np.asarray(self.polygon_xy, float), axis=0)
        return (float(lo[0]), float(lo[1]), float(self.floor_m))

    @property
    def max_world(self) -> tuple[float, float, float]:
        hi = np.max(np.asarray(self.polygon_xy, float), axis=0)
        return (float(hi[0]), float(hi[1]), float(self.ceiling_m))

    def describe(self) -> str:
        pts = [[round(x, 3), round(y, 3)] for x, y in self.polygon_xy]
        return f"polygon {pts} between z {self.floor_m} and {self.ceiling_m}"

    def _inside_xy(self, p: np.ndarray) -> np.ndarray:
        poly = np.asarray(self.polygon_xy, float)
        e0, e1 = poly, np.roll(poly, -1, axis=0)
        x, y = p[:, 0:1], p[:, 1:2]
        # even-odd ray casting towards +x
        straddle = (e0[None, :, 1] > y) != (e1[None, :, 1] > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            x_at = e0[None, :, 0] + (y - e0[None, :, 1]) * (e1[None, :, 0] - e0[None, :, 0]) / (e1[None, :, 1] - e0[None, :, 1])
        inside = (np.count_nonzero(straddle & (x < x_at), axis=1) % 2) == 1
        # on an edge counts as inside
        d = e1 - e0
        t = np.clip(np.sum((p[:, None, :2] - e0[None]) * d[None], axis=2) / np.maximum(np.sum(d * d, axis=1), 1e-12), 0, 1)
        closest = e0[None] + t[..., None] * d[None]
        on_edge = np.any(np.linalg.norm(p[:, None, :2] - closest, axis=2) < 1e-9, axis=1)
        return inside | on_edge

    def outside(self, p_world: np.ndarray) -> np.ndarray:
        """Boolean mask of the (N,3) points outside. The points are taken as a path in order: a point
        whose segment from the previous one crosses a wall counts as outside too (a non-convex room's
        corner can lie between two inside samples)."""
        p = np.atleast_2d(np.asarray(p_world, float))
        out = ~self._inside_xy(p) | (p[:, 2] < self.floor_m) | (p[:, 2] > self.ceiling_m)
        if len(p) > 1:
            poly = np.asarray(self.polygon_xy, float)
            hit = np.any(segments_cross(p[:-1, :2], p[1:, :2], poly, np.roll(poly, -1, axis=0)), axis=1)
            out[1:] |= hit
        return out
