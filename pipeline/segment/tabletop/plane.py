"""The support plane: RANSAC planes of the view and of the prompt's window, and a local refit.

A plane is (n, d) in the camera frame with n . p + d = height above it (m), positive on the camera's side."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d

from .config import TabletopConfig


@dataclass
class _Plane:
    n: np.ndarray      # unit normal in cam, oriented towards the camera
    d: float           # n . p + d = height above the plane (m), > 0 on the camera's side
    inliers: int
    sigma_m: float     # robust residual std of its inliers


def _same_plane(a: _Plane, b: _Plane, tol_m: float = 0.01) -> bool:
    """The same surface found twice (the view's planes and the prompt window's)."""
    return float(a.n @ b.n) > np.cos(np.deg2rad(5)) and abs(a.d - b.d) < tol_m


def _min_height(p: _Plane, cfg: TabletopConfig) -> float:
    lo, hi = cfg.min_height_m
    return float(np.clip(3.5 * p.sigma_m + 0.002, lo, hi))


def _sample_points(z, valid, xr, yr, win, target: int):
    v0, v1, u0, u1 = win
    s = max(1, int(np.sqrt((v1 - v0) * (u1 - u0) / max(1, target))))
    zs, vs = z[v0:v1:s, u0:u1:s], valid[v0:v1:s, u0:u1:s]
    xs, ys = np.broadcast_to(xr[:, u0:u1:s], zs.shape), np.broadcast_to(yr[v0:v1:s, :], zs.shape)
    return np.stack([xs[vs] * zs[vs], ys[vs] * zs[vs], zs[vs]], axis=1).astype(np.float64)


def _fit_planes(pts: np.ndarray, cfg: TabletopConfig, max_planes: int, min_frac: float) -> list[_Plane]:
    if len(pts) < 50:
        return []
    o3d.utility.random.seed(cfg.seed)
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    n0 = len(pts)
    out: list[_Plane] = []
    for _ in range(max_planes):
        if len(pc.points) < max(30, min_frac * n0):
            break
        (a, b, c, d), inl = pc.segment_plane(cfg.plane_dist_m, 3, cfg.plane_iters)
        if len(inl) < min_frac * n0:
            break
        out.append(_plane_from(np.array([a, b, c, d], float), np.asarray(pc.points)[inl]))
        pc = pc.select_by_index(inl, invert=True)
    return out


def _plane_from(abcd: np.ndarray, inliers: np.ndarray) -> _Plane:
    nrm, d = abcd[:3], float(abcd[3])
    k = np.linalg.norm(nrm)
    nrm, d = nrm / k, d / k
    if d < 0:   # orient towards the camera (origin): heights are positive on its side
        nrm, d = -nrm, -d
    r = inliers @ nrm + d
    sigma = 1.4826 * float(np.median(np.abs(r - np.median(r))))
    return _Plane(nrm, d, len(inliers), sigma)


def _refit_local(p: _Plane, pts: np.ndarray, cfg: TabletopConfig) -> _Plane:
    """Least-squares refit on the plane's inliers near the prompt: real depth cameras bend a large
    table by millimetres to centimetres, so the global plane misjudges heights far from its middle."""
    r = pts @ p.n + p.d
    P = pts[np.abs(r) < cfg.plane_dist_m]
    if len(P) < 50:
        return p
    c = P.mean(axis=0)
    nrm = np.linalg.svd(P - c, full_matrices=False)[2][-1]
    if nrm @ p.n < 0:
        nrm = -nrm
    if nrm @ p.n < np.cos(np.deg2rad(10)):   # a different surface won the fit: keep the RANSAC one
        return p
    return _plane_from(np.array([*nrm, -nrm @ c]), P)
