"""Organised Euclidean clusters above the support, the concave-crease split of touching objects,
and which cluster a click means."""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ...errors import Status
from ..base import SegmentPrompt
from .config import TabletopConfig
from .grabcut import _box_mask
from .grid import WorkGrid, heights_at
from .plane import _Plane
from .refusal import Refusal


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


@dataclass(frozen=True, eq=False)
class Selection:
    labels: np.ndarray        # (H, W) int32 cluster label per grid pixel, 0 = not above the support
    n_labels: int
    areas: np.ndarray         # (n_labels,) pixels per label
    selected: set[int]
    geometric: np.ndarray     # (H, W) bool: the selected cluster(s), cut at concave creases
    split_off: np.ndarray     # (H, W) bool: what the crease cut removed (background for GrabCut)


def select_clusters(g: WorkGrid, above: np.ndarray, prompt: SegmentPrompt, refs: list[tuple[int, int]],
                    plane: _Plane, cfg: TabletopConfig) -> Selection:
    """The cluster under each click (their union), or a box's clusters mostly inside it."""
    H, W, box = g.height, g.width, g.box
    labels, n_lab, areas = _clusters(g.depth_m, above, cfg)
    sel: set[int] = set()
    for (u, v), (uw, vw), (ru_, rv_) in zip(prompt.points, g.points, refs):
        lab, why = _label_at(labels, areas, int(round(uw)), int(round(vw)), cfg)
        if lab is None and why == "ambiguous":
            raise Refusal(Status.AMBIGUOUS_OBJECT, f"the click at ({u:g}, {v:g}) lies between two objects; "
                          "click inside the one you mean (or drag a box around it)")
        if lab is None:
            h_mm = float(heights_at(g, plane, np.array([rv_]), np.array([ru_]))[0]) * 1000
            raise Refusal(Status.NO_OBJECT, f"nothing stands above the support surface at the click ({u:g}, {v:g}) "
                          f"(height {h_mm:.0f} mm); click on the object", plane_cam=[*plane.n.tolist(), plane.d])
        sel.add(lab)
    if box is not None and not prompt.points:
        sel.update(_clusters_in_box(labels, n_lab, areas, box, plane, cfg))
    geo = np.isin(labels, list(sel))
    if box is not None:
        geo &= _box_mask(H, W, box, margin=0)
    split_off = np.zeros_like(geo)
    if refs and cfg.concave_split:
        # objects that touch flush (no depth jump) meet in a concave crease; one object's own
        # creases are convex. Cut the cluster there and keep the clicked part(s).
        geo, split_off = _split_concave(g.depth_m, g.x_ray, g.y_ray, geo, refs, g.fx_px, cfg)
    return Selection(labels, n_lab, areas, sel, geo, split_off)


def _clusters_in_box(labels, n_lab: int, areas, box, plane: _Plane, cfg: TabletopConfig) -> list[int]:
    sub = labels[box[1]:box[3], box[0]:box[2]]
    inside = np.bincount(sub.ravel(), minlength=n_lab)
    inside[0] = 0
    frac = inside / np.maximum(areas, 1)
    cand = [i for i in range(1, n_lab) if areas[i] >= cfg.min_cluster_px and frac[i] >= 0.5]
    if not cand and inside.max() >= cfg.min_cluster_px:
        cand = [int(inside.argmax())]
    if not cand:
        raise Refusal(Status.NO_OBJECT, "nothing inside the box stands above the support surface; drag the "
                      "box around an object", plane_cam=[*plane.n.tolist(), plane.d])
    return cand
