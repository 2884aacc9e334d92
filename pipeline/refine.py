"""Collision-aware adjustment of the aligned object against the scene height map -> P*.

The object is a prism: its footprint (convex hull of its cloud's x-y projection, grown by
`footprint_margin_m`) extruded up from its base. At an x-y offset from P_init, the *rest height*
is the lowest base z at which that prism clears every observed surface in its column; this is
where "lift along +z until collision-free, then lower to first contact" ends, computed for every
offset at once as a grey-scale dilation of the height map by the footprint.

Decision, in the order the paper applies it:
  * at P_init itself: resting there must not lift the object more than `lift_tol_m` above P_init
    (else something under the footprint - a wall, a rim, a neighbour - is in lateral collision),
    must be supported (a share of the footprint touching the contact plane: a box balanced on a
    bin's rim is not), and must not drop it more than `max_drop_m` (else the marker was on a
    vertical face or floats: `off_surface`);
  * otherwise search the x-y plane within `search_radius_m` for the nearest offset whose rest is
    supported and not higher than P_init + lift_tol_m; none -> `no_collision_free_point`.
Depth noise: each cell keeps the *highest* reading (so thin walls are never lost), which noise
biases upwards by a few sigma; far from the camera (a stereo camera's sigma grows with range
squared) that alone can exceed a fixed lift tolerance and send a correct point sideways. So the
lift and contact tolerances widen to `noise_sigmas` times the depth noise measured on the marker's
surface by the grounding stage. For the same reason P*.z, when the object rests on the marker's
own surface, is P_init's z (a median of depths) rather than the height map's (a max); otherwise
it is the median height of the supporting cells.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .errors import Status, StageFailure
from .objects import ObjectGeometry
from .scene_model import HeightMap

_NEG = np.float32(-1e6)


@dataclass(frozen=True)
class RefineConfig:
    search_radius_m: float = 0.15
    lift_tol_m: float = 0.015
    max_drop_m: float = 0.05
    contact_tol_m: float = 0.012
    min_support_frac: float = 0.5    # of the observed footprint cells
    min_known_frac: float = 0.6      # footprint cells seen (or filled, see fill_radius_m)
    fill_radius_m: float = 0.10
    max_support_offset: float = 0.4  # touching cells' centroid within this share of the half-footprint
    footprint_margin_m: float = 0.005
    noise_sigmas: float = 4.0        # tolerances >= this many measured noise sigmas
    # visibility: space the scene camera did not see free is an obstacle for the object's column
    visibility: bool = True
    free_column_m: float = 0.5       # the column must be seen free this far above the marker's surface (= plan h_offset)
    unseen_margin_m: float = 0.03    # ...except within this much (or noise_sigmas sigma) above each cell's observed surface
    visibility_step_m: float = 0.02  # column samples up to fine_column_m above the marker's surface...
    fine_column_m: float = 0.15      # ...and every 5 cm above


@dataclass(frozen=True, eq=False)
class Refinement:
    p_star_world: np.ndarray
    offset_m: np.ndarray        # (3,) P* - P_init
    support_frac: float
    known_frac: float
    searched: bool              # True when the lateral search moved the point
    n_candidates: int
    message: str
    p_object_world: np.ndarray  # the object cloud placed at P*


def footprint_kernel(obj: ObjectGeometry, cell_m: float, margin_m: float) -> tuple[np.ndarray, int, int]:
    """Boolean kernel of the footprint on the grid, and the kernel cell (ax, ay) of the base point."""
    rel = obj.p_world[:, :2] - obj.base_point_world[:2]
    hull = cv2.convexHull(rel.astype(np.float32)).reshape(-1, 2)
    ext = np.abs(rel).max(axis=0) + margin_m + cell_m
    half = np.ceil(ext / cell_m).astype(int)
    kw, kh = 2 * half[0] + 1, 2 * half[1] + 1
    k = np.zeros((kh, kw), np.uint8)
    # sub-cell accuracy: rasterise at 4x, then any covered sub-cell marks the cell (conservative)
    ss = 4
    pts = np.round((hull / cell_m + half + 0.5) * ss).astype(np.int32)
    big = np.zeros((kh * ss, kw * ss), np.uint8)
    cv2.fillConvexPoly(big, pts, 1)
    grow = int(np.ceil(margin_m / cell_m * ss))
    if grow > 0:
        big = cv2.dilate(big, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * grow + 1, 2 * grow + 1)))
    k = big.reshape(kh, ss, kw, ss).max(axis=(1, 3))
    if not k.any():
        k[half[1], half[0]] = 1
    return k.astype(bool), int(half[0]), int(half[1])


def refine(obj: ObjectGeometry, p_init_world: np.ndarray, hmap: HeightMap,
           cfg: RefineConfig = RefineConfig(), noise_m: float = 0.0) -> Refinement:
    """noise_m: depth noise (1 sigma, metres) on the marker's surface, from the grounding stage."""
    p_init = np.asarray(p_init_world, float)
    c = hmap.cell_m
    kernel, ax, ay = footprint_kernel(obj, c, cfg.footprint_margin_m)
    n = int(np.ceil(cfg.search_radius_m / c))
    # local crop: candidate offsets [-n, n] around P_init's cell, plus the kernel's reach
    cx, cy = (int(v) for v in hmap.cell_of(p_init[0], p_init[1]))
    mx, my = n + kernel.shape[1], n + kernel.shape[0]
    ny_, nx_ = hmap.shape
    H = np.full((2 * my + 1, 2 * mx + 1), np.nan, np.float32)
    sx0, sy0 = cx - mx, cy - my
    a0, a1 = max(0, sx0), min(nx_, cx + mx + 1)
    b0, b1 = max(0, sy0), min(ny_, cy + my + 1)
    if a0 < a1 and b0 < b1:
        H[b0 - sy0:b1 - sy0, a0 - sx0:a1 - sx0] = hmap.height[b0:b1, a0:a1]
    known = ~np.isnan(H)
    sigma = float(noise_m) if np.isfinite(noise_m) else 0.0
    lift_tol = max(cfg.lift_tol_m, cfg.noise_sigmas * sigma)
    contact_tol = max(cfg.contact_tol_m, cfg.noise_sigmas * sigma)
    Hf = np.where(known, H, _NEG).astype(np.float32)
    z_init = p_init[2]
    # Visibility: the highest space in each column (up to free_column_m above the marker's surface)
    # that the camera did not see free acts as an obstacle, so "lift until free" also lifts out of
    # shadows. Cells within a margin above their observed surface are exempt (depth noise, and a
    # ray grazing a surface sees little just above it).
    top = None
    if cfg.visibility and getattr(hmap, "has_visibility", False):
        margin = max(cfg.unseen_margin_m, cfg.noise_sigmas * sigma)
        lowest = float(np.nanmin(H)) if known.any() else z_init
        # an empty cell's surface: its seen neighbours' (most empty cells are gaps between the
        # sub-sampled depth points), else the lowest seen nearby, else the lowest in the crop
        big = np.where(known, H, np.float32(1e6)).astype(np.float32)
        near = cv2.erode(big, np.ones((5, 5), np.uint8))
        r_f = max(1, int(round(cfg.fill_radius_m / c)))
        wide = cv2.erode(big, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r_f + 1, 2 * r_f + 1)))
        base = np.where(known, H, np.where(near < 1e5, near, np.where(wide < 1e5, wide, min(lowest, z_init - cfg.max_drop_m))))
        # the exemption follows the highest surface seen in the cell or next to it: a cell whose
        # one sub-sampled reading is the floor, seen past a crate's open side, is still at the crate's top
        base = np.maximum(base, cv2.dilate(np.where(known, H, _NEG).astype(np.float32), np.ones((3, 3), np.uint8)))
        base = base.astype(np.float64) + margin
        rows, cols = np.mgrid[0:H.shape[0], 0:H.shape[1]]
        top = hmap.unseen_top(cols.ravel() + sx0, rows.ravel() + sy0, base.ravel(),
                              z_init + lift_tol + cfg.free_column_m, cfg.visibility_step_m,
                              z_fine=z_init + lift_tol + cfg.fine_column_m,
                              fine_band_m=cfg.fine_column_m).reshape(H.shape)
        Hv = np.where(np.isnan(top), Hf, np.maximum(Hf, top.astype(np.float32))).astype(np.float32)
    else:
        Hv = Hf
    # Occlusion: a bin's floor behind its near wall, the table behind an object, are unseen but
    # continue the lower neighbouring surface. For *support* only, fill unseen cells within
    # fill_radius_m of seen ones with the lowest seen height nearby; collision uses seen cells only,
    # so no obstacle is ever invented or erased.
    r_fill = int(round(cfg.fill_radius_m / c))
    if r_fill > 0:
        k_fill = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r_fill + 1, 2 * r_fill + 1))
        low = cv2.erode(np.where(known, H, np.float32(1e6)).astype(np.float32), k_fill)
        fill = (low < 1e5) & ~known
        if top is not None and fill.any():
            # ...but not where the camera saw through that height (a point just below it is seen
            # free): beyond a table's edge nothing is there; behind a box or between the sub-sampled
            # depth points the ray ended on a surface instead
            fy_, fx_ = np.nonzero(fill)
            cxs, cys = hmap.cell_center(fx_ + sx0, fy_ + sy0)
            below = low[fy_, fx_].astype(np.float64) - max(cfg.unseen_margin_m, cfg.noise_sigmas * sigma)
            seen_through, _ = hmap.observed_free(np.stack([cxs, cys, below], 1))
            fill[fy_[seen_through], fx_[seen_through]] = False
        Hs = np.where(known, H, np.where(fill, low, np.nan)).astype(np.float32)
    else:
        Hs = H
    known_s = ~np.isnan(Hs)
    k8 = kernel.astype(np.uint8)
    rest = cv2.dilate(Hv, k8, anchor=(ax, ay), borderType=cv2.BORDER_CONSTANT, borderValue=float(_NEG))
    known_cnt = cv2.filter2D(known_s.astype(np.float32), -1, kernel.astype(np.float32), anchor=(ax, ay),
                             borderType=cv2.BORDER_CONSTANT)
    n_fp = float(kernel.sum())
    # candidate offsets (cells) sorted by distance from P_init
    oy, ox = np.mgrid[-n:n + 1, -n:n + 1]
    d2 = ox ** 2 + oy ** 2
    inside = d2 <= n * n
    ox, oy, d2 = ox[inside], oy[inside], d2[inside]
    order = np.argsort(d2, kind="stable")
    ox, oy = ox[order], oy[order]
    ri, rj = my + oy, mx + ox               # rows/cols in the crop
    rest_c = rest[ri, rj].astype(np.float64)
    known_frac = known_cnt[ri, rj] / n_fp
    fy, fx = np.nonzero(kernel)
    fy, fx = fy - ay, fx - ax

    half_ext = max(1.0, float(min(np.abs(fx).max(), np.abs(fy).max())))

    def support(idx: np.ndarray) -> np.ndarray:
        """Support score per candidate (0 when unstable).

        Supported share of the observed footprint cells, zeroed when the touching cells' centroid is
        far from the base point: an object resting on one wall or edge tips over."""
        vals = Hs[ri[idx, None] + fy[None, :], rj[idx, None] + fx[None, :]]   # (m, n_fp)
        obs = ~np.isnan(vals)
        touch = obs & (vals >= rest_c[idx, None] - contact_tol)
        nt = touch.sum(1)
        frac = nt / np.maximum(1, obs.sum(1))
        cxm = (touch * fx[None, :]).sum(1) / np.maximum(1, nt)
        cym = (touch * fy[None, :]).sum(1) / np.maximum(1, nt)
        return np.where(np.hypot(cxm, cym) <= cfg.max_support_offset * half_ext, frac, 0.0)

    rest_seen_cache: list = []

    def rest_seen_at(i) -> np.ndarray:
        """Rest height from the observed surfaces alone (what the map said before visibility)."""
        if not rest_seen_cache:
            rest_seen_cache.append(cv2.dilate(Hf, k8, anchor=(ax, ay), borderType=cv2.BORDER_CONSTANT,
                                              borderValue=float(_NEG))[ri, rj].astype(np.float64))
        return rest_seen_cache[0][i]

    def _hidden_candidate() -> str:
        """Why the search found nothing, when spots that look free were all in unseen space."""
        rs = rest_seen_at(slice(None))
        cand = np.nonzero((rs <= z_init + lift_tol) & (rest_c > z_init + lift_tol) & (known_frac >= cfg.min_known_frac)
                          & (rs > float(_NEG) / 2))[0]
        if not len(cand):
            return ""
        i = int(cand[0])
        if i == 0:
            return ("; the space above the object at the marker is where the scene camera could not see (hidden "
                    "behind something nearer), so the descent there is not known to be free")
        dz = (rs[i] - z_init) * 100
        return (f"; the nearest spot that looks free, {np.hypot(ox[i], oy[i]) * c * 100:.1f} cm away and "
                f"{abs(dz):.0f} cm {'below' if dz < 0 else 'above'} the marker's surface, is where the scene camera could "
                "not see (hidden behind something nearer), so the space above it is unknown")

    def contact_z(i: int) -> float:
        """Median height of the seen cells the object touches at candidate i (robust to noise)."""
        vals = H[ri[i] + fy, rj[i] + fx]
        t = ~np.isnan(vals) & (vals >= rest_c[i] - contact_tol)
        return float(np.median(vals[t])) if t.any() else float(rest_c[i])

    sup0 = support(np.array([0]))
    rest0, kn0 = rest_c[0], known_frac[0]
    if kn0 < cfg.min_known_frac or rest0 <= float(_NEG) / 2:
        seen0 = float(np.mean(~np.isnan(H[my + fy, mx + fx])))
        raise StageFailure(Status.OFF_SURFACE, f"no observed surface under the object at P_init (only {seen0:.0%} of "
                                               "its footprint was seen by the scene camera): the point is off the "
                                               "mapped scene - pick a point on a surface the camera sees")
    if rest0 < z_init - cfg.max_drop_m:
        raise StageFailure(Status.OFF_SURFACE, f"nothing supports the object at P_init: the highest surface under it is "
                                               f"{(z_init - rest0) * 100:.0f} cm lower (the marker is on a vertical face or "
                                               "floats in the air) - pick a point on a horizontal surface")
    ok0 = rest0 <= z_init + lift_tol and sup0[0] >= cfg.min_support_frac
    if ok0:
        best, frac, searched = 0, sup0[0], False
    else:
        cand = np.nonzero((rest_c <= z_init + lift_tol) & (known_frac >= cfg.min_known_frac)
                          & (rest_c > float(_NEG) / 2))[0]
        best = None
        for chunk in np.array_split(cand, max(1, len(cand) // 64)) if len(cand) else []:
            fr = support(chunk)
            good = np.nonzero(fr >= cfg.min_support_frac)[0]
            if len(good):
                best, frac = int(chunk[good[0]]), fr[good[0]]
                break
        if best is None:
            why = "lifted" if rest0 > z_init + lift_tol else "unsupported"
            if top is not None and rest0 > z_init + lift_tol and rest_seen_at(0) <= z_init + lift_tol:
                why = "lifted out of space the camera did not see"
            hidden = "" if top is None else _hidden_candidate()
            raise StageFailure(Status.NO_COLLISION_FREE_POINT,
                               f"no collision-free, supported spot for the object within {cfg.search_radius_m * 100:.0f} cm "
                               f"of the marker (at the marker it would be {why}: resting "
                               f"{(rest0 - z_init) * 100:+.1f} cm from P_init, {sup0[0]:.0%} supported){hidden} - "
                               "choose another point")
        searched = True
    dx, dy = ox[best] * c, oy[best] * c
    z_star = contact_z(best)
    if not searched and abs(z_star - z_init) <= contact_tol:
        z_star = z_init  # resting on the marker's own surface: its median depth beats a max of cells
    p_star = np.array([p_init[0] + dx, p_init[1] + dy, z_star])
    offset = p_star - p_init
    t = p_star - obj.base_point_world
    msg = ("placed at the marker" if not searched else
           f"moved {np.hypot(dx, dy) * 100:.1f} cm sideways to the nearest collision-free, supported spot")
    if abs(z_star - z_init) > obj.height_m:
        # another surface: allowed only because the column down to it was seen free (unseen space
        # lifts the rest height); say so, it is not where the marker was
        msg += (f", on another surface {abs(z_star - z_init) * 100:.0f} cm {'below' if z_star < z_init else 'above'} the "
                "marker's (the camera saw the space down to it free)")
        if top is None:
            raise StageFailure(Status.NO_COLLISION_FREE_POINT,
                               f"the nearest free, supported spot is on another surface {abs(z_star - z_init) * 100:.0f} cm "
                               f"{'below' if z_star < z_init else 'above'} the marker's, and the scene model has no "
                               "visibility to tell whether the column down to it is free - choose another point")
    return Refinement(p_star_world=p_star, offset_m=offset, support_frac=float(frac), known_frac=float(known_frac[best]),
                      searched=searched, n_candidates=int(len(rest_c)), message=msg, p_object_world=obj.p_world + t)
