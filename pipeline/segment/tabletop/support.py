"""Which plane the prompted object stands on.

With a pose (T_world_cam not the identity) only near-horizontal planes count; of the planes the
prompted point stands above by more than the noise, the nearest one (an object on a pedestal stands
on the pedestal, not on the floor 30 cm below it; the object's own top face is above the click, so it
never qualifies)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...errors import Status
from ...geometry import RGBDFrame
from .config import TabletopConfig
from .grid import WorkGrid, height_image, heights_at
from .plane import _fit_planes, _min_height, _Plane, _refit_local, _same_plane, _sample_points
from .refusal import Refusal


@dataclass(frozen=True, eq=False)
class CandidatePlanes:
    planes: list[_Plane]          # facing up (or parallel to the view's largest plane)
    view_planes: list[_Plane]     # of those fitted, the whole view's (not the prompt window's)
    window_points: np.ndarray     # (N, 3) cam: the prompt window's sampled points, for the local refit
    gravity_prior: bool


@dataclass(frozen=True, eq=False)
class Support:
    plane: _Plane                 # refit near the prompt
    prompt_height_m: float        # the prompt's height above the chosen (RANSAC) plane
    n_planes: int
    gravity_prior: bool


def support_plane(frame: RGBDFrame, g: WorkGrid, refs: list[tuple[int, int]], cfg: TabletopConfig) -> Support:
    cands = candidate_planes(frame, g, refs, cfg)
    best, best_h = _pick_support(g, cands, refs, cfg)
    return Support(_refit_local(best, cands.window_points, cfg), best_h, len(cands.planes), cands.gravity_prior)


def candidate_planes(frame: RGBDFrame, g: WorkGrid, refs: list[tuple[int, int]], cfg: TabletopConfig) -> CandidatePlanes:
    """Planes of the whole view and of a window around the prompt (a small desk under the object
    may not be among the largest planes of the view), those facing up."""
    H, W, box = g.height, g.width, g.box
    if refs:
        cu, cv = np.mean([r[0] for r in refs]), np.mean([r[1] for r in refs])
    else:
        cu, cv = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
    half = int(cfg.local_window * max(H, W) / 2)
    win = (max(0, int(cv) - half), min(H, int(cv) + half), max(0, int(cu) - half), min(W, int(cu) + half))
    local_pts = _sample_points(g.depth_m, g.valid, g.x_ray, g.y_ray, win, cfg.plane_points)
    view_pts = _sample_points(g.depth_m, g.valid, g.x_ray, g.y_ray, (0, H, 0, W), cfg.plane_points)
    global_planes = _fit_planes(view_pts, cfg, cfg.max_planes, cfg.min_plane_frac)
    planes = global_planes + _fit_planes(local_pts, cfg, cfg.max_planes, cfg.min_local_plane_frac)
    use_grav = cfg.use_gravity if isinstance(cfg.use_gravity, bool) else not np.allclose(frame.T_world_cam, np.eye(4))
    if use_grav:
        up_cam = frame.T_world_cam[:3, :3].T @ np.array([0.0, 0.0, 1.0])
    elif global_planes:
        # no pose: the largest plane of a tabletop view is the table (or the floor), so it says where
        # "up" is; without this a box face behind the object would pass for its support
        up_cam = global_planes[0].n
    else:
        up_cam = None   # no pose and no plane of the view: nothing says where up is
    cos_max = np.cos(np.deg2rad(cfg.up_max_angle_deg))
    planes = [p for p in planes if up_cam is not None and float(p.n @ up_cam) >= cos_max]
    if not planes:
        raise Refusal(Status.NO_OBJECT, "found no support surface (no large plane" +
                      (" facing up" if use_grav else " parallel to the largest one") + " in the depth): the object must "
                      "stand on a table or similar surface that the view shows around it")
    return CandidatePlanes(planes, global_planes, local_pts, bool(use_grav))


def _extends_beyond(g: WorkGrid, p: _Plane, mh: float, b) -> bool:
    """More of the plane lies outside the box than in it: a table, not the object's own top face."""
    on = g.valid & (np.abs(height_image(g, p)) <= mh)
    inside = int(on[b[1]:b[3], b[0]:b[2]].sum())
    return int(on.sum()) - inside > inside


def _surface_around(g: WorkGrid, p: _Plane, pts, mh: float, r: int = 10) -> bool:
    """The plane *is* the surface around the clicks (not a RANSAC slice through objects)."""
    for (u, v) in pts:
        vv, uu = np.nonzero(g.valid[max(0, v - r):v + r + 1, max(0, u - r):u + r + 1])
        vv, uu = vv + max(0, v - r), uu + max(0, u - r)
        if np.mean(np.abs(heights_at(g, p, vv, uu)) <= mh) < 0.6:
            return False
    return True


def _pick_support(g: WorkGrid, cands: CandidatePlanes, refs: list[tuple[int, int]],
                  cfg: TabletopConfig) -> tuple[_Plane, float]:
    """The nearest plane the prompt stands above, and the prompt's height over it (m)."""
    box = g.box
    if refs:
        rv, ru = np.array([r[1] for r in refs]), np.array([r[0] for r in refs])
    else:
        vv, uu = np.nonzero(g.valid[box[1]:box[3], box[0]:box[2]])
        rv, ru = vv + box[1], uu + box[0]
    best, best_h, on_plane_of, box_support = None, np.inf, None, None
    for p in cands.planes:
        mh = _min_height(p, cfg)
        h = heights_at(g, p, rv, ru)
        of_view = any(p is q for q in cands.view_planes)
        if refs:
            if of_view and np.all(np.abs(h) <= mh) and _surface_around(g, p, refs, mh):
                on_plane_of = p
            if not np.all(h > mh):
                continue
            ref_h = float(h.max())
        else:
            above = h[h > mh]
            if of_view and np.mean(np.abs(h) <= mh) >= 0.4 and _extends_beyond(g, p, mh, box):
                # a surface that fills much of the box is the support: nothing lower counts
                box_support = p if box_support is None else box_support
            if len(above) < max(cfg.min_cluster_px, 0.1 * len(h)):
                continue
            ref_h = float(np.median(above))
        if ref_h < best_h:
            best, best_h = p, ref_h
    if box_support is not None and (best is None or not _same_plane(best, box_support)):
        raise Refusal(Status.NO_OBJECT, "the box holds only the support surface (nothing stands above it "
                      "inside the box); drag the box around an object", plane_cam=[*box_support.n.tolist(), box_support.d])
    # a click on a surface is a click on the table, not on an object standing on a lower surface (the
    # floor); a nearby parallel plane within an object's height is noise of the same table
    if refs and on_plane_of is not None and (best is None or best_h > cfg.on_plane_gap_m):
        best = None
    if best is None:
        if refs and on_plane_of is not None:
            raise Refusal(Status.NO_OBJECT, "the click lies on the support surface itself (within "
                          f"{_min_height(on_plane_of, cfg) * 1000:.0f} mm of the fitted plane): click on the object",
                          plane_cam=[*on_plane_of.n.tolist(), on_plane_of.d])
        raise Refusal(Status.NO_OBJECT, "nothing under the prompt stands above a support surface; click on "
                      "(or box) an object that rests on a table-like surface seen around it")
    return best, best_h
