"""Ground a pixel in 3D: robust depth at the marker, back-projection, camera -> world.

The paper reads D(u) at the marker pixel. Real depth has holes (0) and flying pixels at depth
edges, and a marker on a bin's rim sits exactly on such an edge. So we look at a small window,
split its valid depths into surfaces (gaps larger than a depth-relative threshold), and take the
median of the surface under the pixel itself — or, if the pixel has no reading, of the surface
nearest to it — widening the window when it holds no reading at all.

Seen obliquely, a flat table's depth changes along the image rows (2.4 mm per row at 2.3 m), so
the median depth is the depth at the middle of the readings, not at the pixel: beside an object
(whose readings are another surface and drop out) the window is one-sided, and the median put the
point 7 mm farther along the ray, 4.4 mm into the table (generated task 025, clean depth). So the
pixel's ray meets a plane fitted to the chosen surface's readings (one refit without points beyond
3 sigma); the median depth remains where the fit has too few points, meets the ray at a grazing
angle, lands outside the surface's depth range, or the readings scatter about it more than the
sensor's noise allows (two surfaces the gap test merged: a plane through both is tilted).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import Status, StageFailure
from .geometry import RGBDFrame, back_project, transform_points
from .localize.click import validate_pixel


@dataclass(frozen=True)
class GroundConfig:
    window_frac: float = 0.008      # half-window as a fraction of the image diagonal (~6 px at 640x480)
    max_window_frac: float = 0.025  # widen up to this when there is no reading (~20 px)
    gap_m: float = 0.02             # depth gap that separates two surfaces...
    gap_rel: float = 0.015          # ...or this fraction of the depth, whichever is larger
    min_support: int = 3            # readings a surface needs to count
    plane_fit: bool = True          # the ray meets the surface's fitted plane (False: its median depth)


@dataclass(frozen=True)
class Grounding:
    pixel: tuple[float, float]
    depth_m: float
    p_cam: np.ndarray
    p_init_world: np.ndarray
    n_readings: int
    window_px: int
    noise_m: float = 0.0      # depth noise on the marker's surface (robust plane-fit residual, 1 sigma)


def robust_depth(depth_m: np.ndarray, u: float, v: float, cfg: GroundConfig = GroundConfig(),
                 return_pixels: bool = False):
    """(depth, number of readings used, half-window) at pixel (u, v); raises StageFailure(no_depth).

    With return_pixels, also the (u, v, depth) readings of the chosen surface."""
    h, w = depth_m.shape
    diag = float(np.hypot(w, h))
    r = max(2, int(round(cfg.window_frac * diag)))
    r_max = max(r, int(round(cfg.max_window_frac * diag)))
    ui, vi = int(round(u)), int(round(v))
    while True:
        y0, y1, x0, x1 = max(0, vi - r), min(h, vi + r + 1), max(0, ui - r), min(w, ui + r + 1)
        win = depth_m[y0:y1, x0:x1]
        valid = np.isfinite(win) & (win > 0)
        if valid.sum() >= cfg.min_support:
            break
        if r >= r_max:
            raise StageFailure(Status.NO_DEPTH, f"no depth reading within {r_max} px of pixel ({u:.0f}, {v:.0f}); "
                                                "the marker sits on a hole in the depth image (dark, shiny or too "
                                                "close/far surface) - pick a point on a textured, matte surface")
        r = min(r_max, r * 2)
    yy, xx = np.nonzero(valid)
    d = win[yy, xx].astype(np.float64)
    dist2 = (yy + y0 - v) ** 2 + (xx + x0 - u) ** 2
    order = np.argsort(d)
    ds = d[order]
    gaps = np.diff(ds) > np.maximum(cfg.gap_m, cfg.gap_rel * ds[:-1])
    surface = np.concatenate([[0], np.cumsum(gaps)])  # surface index per sorted reading
    labels = np.empty_like(surface)
    labels[order] = surface
    # the surface under the pixel (nearest reading), if it has enough support; else the largest
    nearest = labels[np.argmin(dist2)]
    counts = np.bincount(labels)
    pick = nearest if counts[nearest] >= cfg.min_support else int(np.argmax(counts))
    chosen = labels == pick
    sel = d[chosen]
    out = (float(np.median(sel)), int(sel.size), r)
    if return_pixels:
        return out + ((xx[chosen] + x0).astype(float), (yy[chosen] + y0).astype(float), sel)
    return out


def _plane(p: np.ndarray, centre=np.mean) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(centre, unit normal, residuals) of the total-least-squares plane through points p (N, 3)."""
    c = centre(p, axis=0)
    normal = np.linalg.svd(p - c, full_matrices=False)[2][-1]
    return c, normal, (p - c) @ normal


def _mad_sigma(r: np.ndarray) -> float:
    return 1.4826 * float(np.median(np.abs(r - np.median(r))))


def ray_plane_depth(p_cam: np.ndarray, u: float, v: float, intr, max_scatter_m: float | None = None) -> float | None:
    """Depth (camera z) where pixel (u, v)'s ray meets the plane fitted to p_cam (the chosen
    surface's readings, camera frame); None when the fit cannot be trusted (see the module doc).
    max_scatter_m: readings scattering more about the plane are two surfaces the gap test merged
    (an object's face beside the table, under noise) - a plane through both is tilted, the median
    is not."""
    if len(p_cam) < 8:
        return None
    c, n, r = _plane(p_cam)
    sigma = _mad_sigma(r)
    if max_scatter_m is not None and sigma > max_scatter_m:
        return None
    keep = np.abs(r - np.median(r)) <= max(3.0 * sigma, 1e-4)
    if keep.sum() < 8:
        return None
    c, n, _ = _plane(p_cam[keep])
    ray = np.array([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, 1.0])
    den = float(n @ ray)
    if abs(den) < 0.2 * np.linalg.norm(ray):      # within ~12 deg of grazing: the depth is ill-posed
        return None
    z = float(n @ c) / den
    zs = p_cam[keep, 2]
    slack = max(0.5 * float(zs.max() - zs.min()), 1e-3)
    if not (zs.min() - slack <= z <= zs.max() + slack):
        return None
    return z


def surface_noise_m(p: np.ndarray) -> float:
    """Robust 1-sigma residual of points about their best-fit plane (0 with too few points)."""
    if len(p) < 8:
        return 0.0
    return _mad_sigma(_plane(p, np.median)[2])


def ground_pixel(scene: RGBDFrame, pixel, cfg: GroundConfig = GroundConfig(), sensor=None) -> Grounding:
    """Pixel on the scene image -> P_init in the world frame. sensor: the scene camera's
    SensorModel; readings scattering over 1.5 of its sigmas (+1 mm) about a plane are no one plane."""
    u, v = validate_pixel(pixel, scene.width, scene.height)
    d, n, r, su, sv, sd = robust_depth(scene.depth_m, u, v, cfg, return_pixels=True)
    pts = back_project(su, sv, sd, scene.intrinsics)
    if cfg.plane_fit:
        cap = None if sensor is None else 1.5 * float(sensor.sigma_m(d)) + 0.001
        z = ray_plane_depth(pts, u, v, scene.intrinsics, cap)
        d = d if z is None else z
    p_cam = back_project(u, v, d, scene.intrinsics)[0]
    p_world = transform_points(scene.T_world_cam, p_cam[None])[0]
    noise = surface_noise_m(pts)
    return Grounding(pixel=(u, v), depth_m=d, p_cam=p_cam, p_init_world=p_world, n_readings=n, window_px=r,
                     noise_m=noise)
