"""`tabletop`: the geometric segmentation of an object standing on a support surface, from RGB-D.

1. Support plane by RANSAC (open3d `segment_plane`, repeated to get the few largest planes of a
   subsampled cloud). The support is the plane *under the prompt*: with a pose (T_world_cam not the
   identity) only near-horizontal planes count; of the planes the prompted point stands above by
   more than the noise, the nearest one (an object on a pedestal stands on the pedestal, not on the
   floor 30 cm below it; the object's own top face is above the click, so it never qualifies).
2. Points above it: per-pixel height over the plane (z * (n . ray) + d, no cloud needed), above
   `min_height` (adaptive: the plane's own residual noise) and below `max_height_m`.
3. Euclidean clusters on the organised cloud: neighbouring pixels belong together unless their
   depths jump by more than `edge_abs_m + edge_rel * z` (PCL's organised connected components).
   This splits an object from the one it touches wherever one occludes the other, and drops
   flying pixels (they jump to both sides). It is linear in the pixels, where DBSCAN on the same
   cloud was ~10x slower at 1280x720.
4. The cluster under the click (several clicks: their union; a box: the clusters mostly inside it).
5. Image-level refinement: GrabCut on a crop around the cluster, seeded by it: the eroded
   cluster is sure foreground, other clusters and pixels below the plane sure background, the rim
   (where depth has holes and the object's lowest millimetres read as plane) is decided by colour.

A name alone is refused (`bad_prompt`): geometry cannot read names; `sam`/`sam-http` (SAM 3) can.
"""
from __future__ import annotations

import asyncio
import time
from dataclasses import dataclass, replace
from typing import Any, ClassVar

import cv2
import numpy as np
import open3d as o3d

from ..errors import Status
from ..geometry import RGBDFrame
from .base import SegmentationResult, SegmentPrompt, failure


@dataclass(frozen=True)
class TabletopConfig:
    plane_dist_m: float = 0.008       # RANSAC inlier distance
    plane_iters: int = 60
    plane_points: int = 8000          # RANSAC on about this many pixels (a regular subsample) ...
    max_planes: int = 3               # ... of the whole view and of the window around the prompt
    local_window: float = 0.5         # that window's side, as a share of the image's larger side
    min_plane_frac: float = 0.04      # of the sampled points; smaller planes are object faces
    min_local_plane_frac: float = 0.12  # the same in the window around the prompt
    up_max_angle_deg: float = 20.0    # the support's normal within this of up (world +z, or the largest plane's)
    use_gravity: str | bool = "auto"  # auto: when T_world_cam is not the identity
    min_height_m: tuple[float, float] = (0.004, 0.015)   # adaptive above-plane threshold, clamped
    max_height_m: float = 1.0
    on_plane_gap_m: float = 0.08      # a click on a plane with the next support this far below: on the table
    edge_abs_m: float = 0.008         # neighbour depth jump that separates clusters ...
    edge_rel: float = 0.015           # ... + this share of the depth
    min_cluster_px: int = 40
    search_px: int = 6                # a click without depth or between clusters looks this far
    concave_split: bool = True
    concave_baseline_m: float = 0.008  # normals and the crease test over about this distance
    concave_thr: float = 0.6          # (n_i - n_j) . (p_i - p_j) / |p_i - p_j| below minus this = concave crease
    refine: bool = True
    grabcut_iters: int = 2
    grabcut_max_side: int = 128       # the crop is downscaled to this for GrabCut
    work_max_side: int = 800          # geometry on every 2nd pixel above this size (0: always full)
    seed: int = 0


@dataclass
class _Plane:
    n: np.ndarray      # unit normal in cam, oriented towards the camera
    d: float           # n . p + d = height above the plane (m), > 0 on the camera's side
    inliers: int
    sigma_m: float     # robust residual std of its inliers


class TabletopSegmenter:
    name: ClassVar[str] = "tabletop"

    def __init__(self, **config: Any):
        fields = TabletopConfig.__dataclass_fields__
        unknown = set(config) - set(fields)
        if unknown:
            from ..errors import InputError
            raise InputError("segmenter.tabletop", f"unknown option(s) {sorted(unknown)}; known: {', '.join(fields)}")
        cfg = TabletopConfig()
        for k, v in config.items():   # CLI/API values arrive as strings
            t = type(getattr(cfg, k))
            if isinstance(v, str) and t in (int, float):
                v = t(v)
            elif isinstance(v, str) and t is bool:
                v = v.lower() in ("1", "true", "yes", "on")
            cfg = replace(cfg, **{k: v})
        self.config = cfg

    async def segment(self, frame: RGBDFrame, prompt: SegmentPrompt) -> SegmentationResult:
        # ~0.1 s of CPU: off the event loop so an API serving other requests stays responsive
        return await asyncio.to_thread(segment_tabletop, frame, prompt, self.config)


# ---------------------------------------------------------------------------------------------
def segment_tabletop(frame: RGBDFrame, prompt: SegmentPrompt, cfg: TabletopConfig = TabletopConfig()) -> SegmentationResult:
    t0 = time.perf_counter()
    name = TabletopSegmenter.name
    H, W = frame.height, frame.width
    if not prompt.points and prompt.box is None:
        return failure(name, Status.BAD_PROMPT,
                       f"tabletop segments by geometry and cannot find an object by its name ({prompt.text!r}); "
                       "click on the object or drag a box around it, or use a backend that understands names: "
                       "sam-http (scripts/serve_sam.py, SAM 3) or sam (pip install -e '.[gpu]')")
    for (u, v) in prompt.points:
        if not (0 <= u <= W - 1 and 0 <= v <= H - 1):
            return failure(name, Status.BAD_PROMPT, f"the click at ({u:g}, {v:g}) lies outside the {W}x{H} image; "
                           "click on the object inside the picture")
    box = None
    if prompt.box is not None:
        x0, y0, x1, y1 = prompt.box
        bx0, by0, bx1, by1 = max(0, int(np.floor(x0))), max(0, int(np.floor(y0))), min(W, int(np.ceil(x1))), min(H, int(np.ceil(y1)))
        if bx1 - bx0 < 3 or by1 - by0 < 3:
            return failure(name, Status.BAD_PROMPT, f"the box ({x0:g},{y0:g})-({x1:g},{y1:g}) has no area inside the "
                           f"{W}x{H} image; drag a box around the object")
        box = (bx0, by0, bx1, by1)

    # the geometry runs on every s-th pixel of a large frame (GrabCut puts the edge back at full
    # resolution): 4x less work at 1280x720 for the same IoU
    sc = max(1, int(np.ceil(max(H, W) / cfg.work_max_side))) if cfg.work_max_side else 1
    Hf, Wf, box_f = H, W, box
    if sc > 1:
        H, W = (H + sc - 1) // sc, (W + sc - 1) // sc
        if box is not None:
            box = (box[0] // sc, box[1] // sc, -(-box[2] // sc), -(-box[3] // sc))
    pts = [(min(W - 1.0, u / sc), min(H - 1.0, v / sc)) for (u, v) in prompt.points]
    z = frame.depth_m[::sc, ::sc]
    valid = np.isfinite(z) & (z > 0)
    z = np.where(valid, z, 0).astype(np.float32)
    intr = frame.intrinsics
    fx, fy, cx, cy = intr.fx / sc, intr.fy / sc, intr.cx / sc, intr.cy / sc
    xr = ((np.arange(W, dtype=np.float32) - cx) / fx)[None, :]
    yr = ((np.arange(H, dtype=np.float32) - cy) / fy)[:, None]

    # -- the prompt's reference pixels (with depth)
    refs: list[tuple[int, int]] = []
    for (u, v), (uw, vw) in zip(prompt.points, pts):
        px = _nearest_valid(valid, int(round(uw)), int(round(vw)), cfg.search_px)
        if px is None:
            return failure(name, Status.NO_DEPTH, f"the click at ({u:g}, {v:g}) has no depth reading within "
                           f"{cfg.search_px} px (a hole: dark, shiny or too near/far); click on a part of the object "
                           "the depth camera sees, or drag a box around it")
        refs.append(px)
    if box is not None and not refs:
        bv = valid[box[1]:box[3], box[0]:box[2]]
        if bv.sum() < cfg.min_cluster_px:
            return failure(name, Status.NO_DEPTH, "the box holds almost no depth readings; drag it around an object "
                           "the depth camera sees")

    # -- support plane
    t1 = time.perf_counter()
    # planes of the whole view and of a window around the prompt (a small desk under the object
    # may not be among the largest planes of the view)
    if refs:
        cu, cv = np.mean([r[0] for r in refs]), np.mean([r[1] for r in refs])
    else:
        cu, cv = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
    half = int(cfg.local_window * max(H, W) / 2)
    win = (max(0, int(cv) - half), min(H, int(cv) + half), max(0, int(cu) - half), min(W, int(cu) + half))
    local_pts = _sample_points(z, valid, xr, yr, win, cfg.plane_points)
    global_planes = _fit_planes(_sample_points(z, valid, xr, yr, (0, H, 0, W), cfg.plane_points), cfg, cfg.max_planes,
                                 cfg.min_plane_frac)
    planes = global_planes + _fit_planes(local_pts, cfg, cfg.max_planes, cfg.min_local_plane_frac)
    use_grav = cfg.use_gravity if isinstance(cfg.use_gravity, bool) else not np.allclose(frame.T_world_cam, np.eye(4))
    if use_grav:
        up_cam = frame.T_world_cam[:3, :3].T @ np.array([0.0, 0.0, 1.0])
    elif global_planes:
        # no pose: the largest plane of a tabletop view is the table (or the floor), so it says where
        # "up" is; without this a box face behind the object would pass for its support
        up_cam = global_planes[0].n
    planes = [p for p in planes if float(p.n @ up_cam) >= np.cos(np.deg2rad(cfg.up_max_angle_deg))]
    if not planes:
        return failure(name, Status.NO_OBJECT, "found no support surface (no large plane" +
                       (" facing up" if use_grav else " parallel to the largest one") + " in the depth): the object must stand on a table or "
                       "similar surface that the view shows around it")

    def heights(p: _Plane, vv: np.ndarray, uu: np.ndarray) -> np.ndarray:
        zz = z[vv, uu]
        return zz * (p.n[0] * xr[0, uu] + p.n[1] * yr[vv, 0] + p.n[2]) + p.d

    def _extends_beyond(p: _Plane, mh: float, b) -> bool:
        """More of the plane lies outside the box than in it: a table, not the object's own top face."""
        hh = z * (np.float32(p.n[0]) * xr + np.float32(p.n[1]) * yr + np.float32(p.n[2])) + np.float32(p.d)
        on = valid & (np.abs(hh) <= mh)
        inside = int(on[b[1]:b[3], b[0]:b[2]].sum())
        return int(on.sum()) - inside > inside

    def _surface_around(p: _Plane, pts, mh: float, r: int = 10) -> bool:
        """The plane *is* the surface around the clicks (not a RANSAC slice through objects)."""
        for (u, v) in pts:
            vv, uu = np.nonzero(valid[max(0, v - r):v + r + 1, max(0, u - r):u + r + 1])
            vv, uu = vv + max(0, v - r), uu + max(0, u - r)
            if np.mean(np.abs(heights(p, vv, uu)) <= mh) < 0.6:
                return False
        return True

    if refs:
        rv = np.array([r[1] for r in refs])
        ru = np.array([r[0] for r in refs])
    else:
        vv, uu = np.nonzero(valid[box[1]:box[3], box[0]:box[2]])
        rv, ru = vv + box[1], uu + box[0]
    best, best_h, on_plane_of, box_support = None, np.inf, None, None
    for p in planes:
        mh = _min_height(p, cfg)
        h = heights(p, rv, ru)
        if refs:
            if any(p is g for g in global_planes) and np.all(np.abs(h) <= mh) and _surface_around(p, refs, mh):
                on_plane_of = p
            if np.all(h > mh):
                ref_h = float(h.max())
            else:
                continue
        else:
            above = h[h > mh]
            if (any(p is g for g in global_planes) and np.mean(np.abs(h) <= mh) >= 0.4
                    and _extends_beyond(p, mh, box)):
                # a surface that fills much of the box is the support: nothing lower counts
                box_support = p if box_support is None else box_support
            if len(above) < max(cfg.min_cluster_px, 0.1 * len(h)):
                continue
            ref_h = float(np.median(above))
        if ref_h < best_h:
            best, best_h = p, ref_h
    if box_support is not None and (best is None or not _same_plane(best, box_support)):
        return failure(name, Status.NO_OBJECT, "the box holds only the support surface (nothing stands above it "
                       "inside the box); drag the box around an object",
                       plane_cam=[*box_support.n.tolist(), box_support.d])
    # a click on a surface is a click on the table, not on an object standing on a lower surface (the
    # floor); a nearby parallel plane within an object's height is noise of the same table
    if refs and on_plane_of is not None and (best is None or best_h > cfg.on_plane_gap_m):
        best = None
    if best is None:
        if refs and on_plane_of is not None:
            return failure(name, Status.NO_OBJECT, "the click lies on the support surface itself (within "
                           f"{_min_height(on_plane_of, cfg) * 1000:.0f} mm of the fitted plane): click on the object",
                           plane_cam=[*on_plane_of.n.tolist(), on_plane_of.d])
        return failure(name, Status.NO_OBJECT, "nothing under the prompt stands above a support surface; click on "
                       "(or box) an object that rests on a table-like surface seen around it")
    plane = _refit_local(best, local_pts, cfg)
    min_h = _min_height(plane, cfg)
    n = plane.n.astype(np.float32)
    h_img = z * (n[0] * xr + n[1] * yr + n[2]) + np.float32(plane.d)
    above = valid & (h_img > min_h) & (h_img < cfg.max_height_m)
    t2 = time.perf_counter()

    # -- organised Euclidean clusters
    labels, n_lab, areas = _clusters(z, above, cfg)
    sel: set[int] = set()
    for (u, v), (uw, vw), (ru_, rv_) in zip(prompt.points, pts, refs):
        lab, why = _label_at(labels, areas, int(round(uw)), int(round(vw)), cfg)
        if lab is None and why == "ambiguous":
            return failure(name, Status.AMBIGUOUS_OBJECT, f"the click at ({u:g}, {v:g}) lies between two objects; "
                           "click inside the one you mean (or drag a box around it)")
        if lab is None:
            return failure(name, Status.NO_OBJECT, f"nothing stands above the support surface at the click ({u:g}, {v:g}) "
                           f"(height {float(heights(plane, np.array([rv_]), np.array([ru_]))[0]) * 1000:.0f} mm); "
                           "click on the object", plane_cam=[*plane.n.tolist(), plane.d])
        sel.add(lab)
    if box is not None and not prompt.points:
        sub = labels[box[1]:box[3], box[0]:box[2]]
        inside = np.bincount(sub.ravel(), minlength=n_lab)
        inside[0] = 0
        frac = inside / np.maximum(areas, 1)
        cand = [i for i in range(1, n_lab) if areas[i] >= cfg.min_cluster_px and frac[i] >= 0.5]
        if not cand and inside.max() >= cfg.min_cluster_px:
            cand = [int(inside.argmax())]
        if not cand:
            return failure(name, Status.NO_OBJECT, "nothing inside the box stands above the support surface; drag the "
                           "box around an object", plane_cam=[*plane.n.tolist(), plane.d])
        sel.update(cand)
    geo = np.isin(labels, list(sel))
    if box is not None:
        geo &= _box_mask(H, W, box, margin=0)
    split_off = np.zeros_like(geo)
    if refs and cfg.concave_split:
        # objects that touch flush (no depth jump) meet in a concave crease; one object's own
        # creases are convex. Cut the cluster there and keep the clicked part(s).
        geo, split_off = _split_concave(z, xr, yr, geo, refs, fx, cfg)
    t3 = time.perf_counter()

    # -- image-level refinement
    others = ((labels > 0) & ~geo & (areas[labels] >= cfg.min_cluster_px)) | split_off
    below = valid & (h_img < -3 * min_h)
    if sc > 1:   # back onto the frame's grid
        def up(m):
            return cv2.resize(m.astype(np.uint8), (Wf, Hf), interpolation=cv2.INTER_NEAREST) > 0
        geo, others, below = up(geo), up(others), up(below)
        h_img = cv2.resize(h_img, (Wf, Hf), interpolation=cv2.INTER_NEAREST)
        refs = [(min(Wf - 1, u * sc), min(Hf - 1, v * sc)) for (u, v) in refs]
        H, W, box = Hf, Wf, box_f
        valid = np.isfinite(frame.depth_m) & (frame.depth_m > 0)
    mask = _refine(frame.color, geo, valid, others, below, box, cfg) if cfg.refine else _fill(geo)
    if box is not None:
        bx = _box_mask(H, W, box, margin=max(2, int(0.03 * max(box[2] - box[0], box[3] - box[1]))))
        mask &= bx
    # the prompted pixels must stay in (GrabCut may drop a click on a shadowed face)
    for (u, v) in refs:
        if not mask[v, u]:
            mask |= _fill(geo)
            break
    t4 = time.perf_counter()
    score = float((mask & geo).sum() / max(1, (mask | geo).sum()))
    ev = {"plane_cam": [round(float(x), 5) for x in plane.n] + [round(float(plane.d), 5)],
          "plane_sigma_mm": round(plane.sigma_m * 1000, 2), "min_height_mm": round(min_h * 1000, 2),
          "prompt_height_mm": round(best_h * 1000, 1), "n_planes": len(planes), "gravity_prior": bool(use_grav),
          "clusters": int(n_lab - 1), "selected": sorted(int(s) for s in sel), "geometric_area_px": int(geo.sum()),
          "geometric_mask": geo, "height_m": h_img}
    return SegmentationResult(mask=mask, status=Status.OK, backend=name,
                              message=f"object segmented: {int(mask.sum())} px, {best_h * 100:.1f} cm above the support",
                              score=score, evidence=ev,
                              timings_ms={"prompt": (t1 - t0) * 1e3, "plane": (t2 - t1) * 1e3, "clusters": (t3 - t2) * 1e3,
                                          "refine": (t4 - t3) * 1e3, "total": (t4 - t0) * 1e3})


# ---------------------------------------------------------------------------------------------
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


def _clusters(z: np.ndarray, above: np.ndarray, cfg: TabletopConfig):
    thr = cfg.edge_abs_m + cfg.edge_rel * z
    # a pixel next to a jump is cut only on the far side, so a cluster keeps its own rim
    far = np.zeros_like(above)
    zf = np.where(above, z, np.inf)
    for ax, sl_a, sl_b in ((1, np.s_[:, 1:], np.s_[:, :-1]), (0, np.s_[1:], np.s_[:-1])):
        a, b = zf[sl_a], zf[sl_b]
        with np.errstate(invalid="ignore"):   # inf - inf between two pixels that are not above
            jump = np.abs(a - b) > np.minimum(thr[sl_a], thr[sl_b])
        far[sl_a] |= jump & (a > b)
        far[sl_b] |= jump & (b > a)
    keep = above & ~far
    n_lab, labels, stats, _ = cv2.connectedComponentsWithStats(keep.astype(np.uint8), connectivity=4)
    return labels, n_lab, stats[:, cv2.CC_STAT_AREA].astype(np.int64)


def _split_concave(z, xr, yr, geo, refs, fx: float, cfg: TabletopConfig):
    """LCCP's convexity criterion on the organised cloud, inside the cluster's bounding box."""
    H, W = geo.shape
    vv, uu = np.nonzero(geo)
    zc = float(np.median(z[vv, uu]))
    k = int(np.clip(round(cfg.concave_baseline_m * fx / max(zc, 1e-3) / 2), 2, 12))
    y0, y1 = max(0, vv.min() - k), min(H, vv.max() + k + 1)
    x0, x1 = max(0, uu.min() - k), min(W, uu.max() + k + 1)
    g = geo[y0:y1, x0:x1]
    zz = cv2.blur(np.where(g, z[y0:y1, x0:x1], 0).astype(np.float32), (3, 3))
    wt = cv2.blur(g.astype(np.float32), (3, 3))
    zz = np.where(g & (wt > 0), zz / np.maximum(wt, 1e-6), 0)
    P = np.stack([xr[:, x0:x1] * zz, yr[y0:y1, :] * zz, zz], axis=-1)
    gx = np.zeros_like(P)
    gy = np.zeros_like(P)
    gx[:, k:-k] = P[:, 2 * k:] - P[:, :-2 * k]
    gy[k:-k] = P[2 * k:] - P[:-2 * k]
    n = np.cross(gx, gy)
    nn = np.linalg.norm(n, axis=-1, keepdims=True)
    n = np.where(nn > 0, n / np.maximum(nn, 1e-12), 0)
    flip = (n * P).sum(-1) > 0                       # towards the camera
    n[flip] *= -1
    ok = g & (nn[..., 0] > 0)
    concave = np.zeros_like(g)
    for dv, du in ((0, k), (k, 0), (k, k), (k, -k)):
        a = (slice(0, g.shape[0] - dv), slice(max(0, -du), g.shape[1] - max(0, du)))
        b = (slice(dv, g.shape[0]), slice(max(0, du), g.shape[1] - max(0, -du) if du < 0 else g.shape[1]))
        dp = P[a] - P[b]
        dn = n[a] - n[b]
        c = (dn * dp).sum(-1) / np.maximum(np.linalg.norm(dp, axis=-1), 1e-9)
        cc = (c < -cfg.concave_thr) & ok[a] & ok[b]
        concave[a] |= cc
        concave[b] |= cc
    parts_n, parts, st, _ = cv2.connectedComponentsWithStats((g & ~concave).astype(np.uint8), connectivity=4)
    area = st[:, cv2.CC_STAT_AREA]
    big = [i for i in range(1, parts_n) if area[i] >= max(cfg.min_cluster_px, 0.12 * g.sum())]
    clicked = set()
    for (u, v) in refs:
        if y0 <= v < y1 and x0 <= u < x1:
            lab = int(parts[v - y0, u - x0])
            if lab == 0:   # on the crease itself: the nearest part
                win = parts[max(0, v - y0 - k):v - y0 + k + 1, max(0, u - x0 - k):u - x0 + k + 1]
                cnt = np.bincount(win.ravel(), minlength=parts_n)
                cnt[0] = 0
                lab = int(cnt.argmax()) if cnt.max() > 0 else 0
            clicked.add(lab)
    drop = [i for i in big if i not in clicked]
    if not drop or not (clicked & set(big)):
        return geo, np.zeros_like(geo)
    off = np.zeros_like(geo)
    off[y0:y1, x0:x1] = np.isin(parts, drop)
    return geo & ~off, off


def _label_at(labels: np.ndarray, areas: np.ndarray, u: int, v: int, cfg: TabletopConfig):
    lab = int(labels[v, u])
    if lab > 0 and areas[lab] >= cfg.min_cluster_px:
        return lab, ""
    r = cfg.search_px
    H, W = labels.shape
    win = labels[max(0, v - r):v + r + 1, max(0, u - r):u + r + 1]
    cnt = np.bincount(win.ravel(), minlength=len(areas))
    cnt[0] = 0
    cnt[areas < cfg.min_cluster_px] = 0
    if cnt.sum() == 0:
        return None, "none"
    order = np.argsort(cnt)[::-1]
    if cnt[order[1]] > 0.6 * cnt[order[0]] and cnt[order[1]] >= 3:
        return None, "ambiguous"
    return int(order[0]), ""


def _nearest_valid(valid: np.ndarray, u: int, v: int, r: int) -> tuple[int, int] | None:
    if valid[v, u]:
        return (u, v)
    H, W = valid.shape
    v0, u0 = max(0, v - r), max(0, u - r)
    win = valid[v0:v + r + 1, u0:u + r + 1]
    vv, uu = np.nonzero(win)
    if len(vv) == 0:
        return None
    i = int(np.argmin((vv + v0 - v) ** 2 + (uu + u0 - u) ** 2))
    return (int(uu[i] + u0), int(vv[i] + v0))


def _box_mask(H: int, W: int, box, margin: int) -> np.ndarray:
    m = np.zeros((H, W), bool)
    x0, y0, x1, y1 = box
    m[max(0, y0 - margin):min(H, y1 + margin), max(0, x0 - margin):min(W, x1 + margin)] = True
    return m


def _fill(mask: np.ndarray, close_px: int = 2) -> np.ndarray:
    """Close small gaps (depth cuts, holes) and fill the interior of the outer contour(s)."""
    m = mask.astype(np.uint8)
    if close_px > 0:
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * close_px + 1,) * 2)
        m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, k)
    contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    out = np.zeros_like(m)
    cv2.drawContours(out, contours, -1, 1, -1)
    return out > 0


def _refine(color, geo, valid, others, below, box, cfg: TabletopConfig) -> np.ndarray:
    """GrabCut seeded by the geometric mask, all on a crop around it (the frame's other pixels are
    never touched: at 1280x720 whole-frame morphology cost more than GrabCut itself)."""
    H, W = geo.shape
    vv, uu = np.nonzero(geo)
    size = max(uu.max() - uu.min(), vv.max() - vv.min()) + 1
    pad = int(max(12, 0.25 * size))
    x0, x1 = max(0, uu.min() - pad), min(W, uu.max() + pad + 1)
    y0, y1 = max(0, vv.min() - pad), min(H, vv.max() + pad + 1)
    g_c, oth_c = geo[y0:y1, x0:x1], others[y0:y1, x0:x1]
    filled = _fill(g_c)
    full = np.zeros((H, W), bool)

    def paste(m):
        full[y0:y1, x0:x1] = m
        return full

    scale = min(1.0, cfg.grabcut_max_side / max(x1 - x0, y1 - y0))
    cw, ch = max(8, int(round((x1 - x0) * scale))), max(8, int(round((y1 - y0) * scale)))

    def small(c, interp=cv2.INTER_NEAREST):
        if c.dtype == bool:
            c = c.astype(np.uint8)
        return cv2.resize(c, (cw, ch), interpolation=interp) if scale < 1 else c

    img = small(color[y0:y1, x0:x1], cv2.INTER_AREA)
    f = small(filled) > 0
    r = max(2, int(round(0.06 * size * scale)))   # rim width on the crop's grid
    ker = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1,) * 2)
    sure_fg = cv2.erode(f.astype(np.uint8), ker) > 0
    near = cv2.dilate(f.astype(np.uint8), ker) > 0
    gc = np.full(f.shape, cv2.GC_BGD, np.uint8)
    gc[near] = cv2.GC_PR_BGD
    gc[f] = cv2.GC_PR_FGD
    gc[sure_fg] = cv2.GC_FGD
    gc[(small(oth_c) > 0) & ~sure_fg] = cv2.GC_BGD
    gc[(small(below[y0:y1, x0:x1]) > 0) & ~sure_fg] = cv2.GC_BGD
    if box is not None:
        gc[~(small(_box_mask(H, W, box, 2)[y0:y1, x0:x1]) > 0)] = cv2.GC_BGD
    if not (gc == cv2.GC_FGD).any() or (gc == cv2.GC_BGD).sum() < 20:
        return paste(filled)
    bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
    cv2.setRNGSeed(cfg.seed)
    try:
        cv2.grabCut(np.ascontiguousarray(img[..., ::-1]), gc, None, bgd, fgd, cfg.grabcut_iters, cv2.GC_INIT_WITH_MASK)
    except cv2.error:
        return paste(filled)
    fg = ((gc == cv2.GC_FGD) | (gc == cv2.GC_PR_FGD)).astype(np.uint8)
    if scale < 1:
        # upsample the soft edge, not the blocky one
        fg = cv2.resize(fg.astype(np.float32), (x1 - x0, y1 - y0), interpolation=cv2.INTER_LINEAR) > 0.5
    out = (fg > 0) & ~oth_c
    # keep the connected part(s) that overlap the geometric cluster, filled
    n, lab = cv2.connectedComponents(out.astype(np.uint8), connectivity=8)
    if n > 2:
        hit = np.unique(lab[g_c & out])
        out = np.isin(lab, hit[hit > 0])
    return paste(_fill(out, close_px=1))
