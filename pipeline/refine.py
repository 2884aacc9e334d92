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
own surface, is P_init's z (a median of depths) rather than the height map's (a max), lifted by
the part of the noise every reading there shares (`rest_lift_sigmas`, the sensor's `common_frac`:
no median removes it, and below the true top the object would be inside its support); otherwise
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
    # resting on the marker's own surface, the base sits this many of the sensor's common-noise sigmas
    # (HeightMap.sensor.common_frac x the measured noise) above the marker's median depth: that part of
    # the error is shared by every reading there, and a pose below its support is inside it
    rest_lift_sigmas: float = 1.0
    # visibility: space the scene camera did not see free is an obstacle for the object's column
    visibility: bool = True
    free_column_m: float = 0.5       # the column must be seen free this far above the marker's surface (= plan h_offset)
    unseen_margin_m: float = 0.03    # ...except within this much (or noise_sigmas sigma) above each cell's observed surface
    visibility_step_m: float = 0.02  # column samples up to fine_column_m above the marker's surface...
    fine_column_m: float = 0.15      # ...and every 5 cm above
    # a surface seen only in part (issue #21): the column over a seen cell may be hidden, above the
    # object's top, behind something standing in front (not over the cell): that band is not an obstacle
    occluded_band: bool = True
    occluder_clear_m: float = 0.02   # the occluding reading lies at least this far sideways of the cell
    band_clear_m: float = 0.005      # the band starts this far above the object's top resting on the marker's surface
    # yaw (issue #23, pipeline/refine_yaw.py): turn the object when it does not fit at its held yaw;
    # False = translation only (the behaviour before, and no yaw in the plan)
    yaw: bool = True
    held_yaw_deg: float = 90.0       # world (ENU) yaw the object is carried at: the executor's heading, PX4 yaw 0 = north
    yaw_step_deg: float = 15.0       # coarse candidate turns...
    yaw_fine_deg: float = 2.5        # ...and finer ones within yaw_fine_span_deg of where the footprint lines up
    yaw_fine_span_deg: float = 7.5   # with the free space (coarse turns overlapping the obstacles least, the container's axis)


@dataclass(frozen=True, eq=False)
class Refinement:
    p_star_world: np.ndarray
    offset_m: np.ndarray        # (3,) P* - P_init
    support_frac: float
    known_frac: float
    searched: bool              # True when the lateral search moved the point
    n_candidates: int
    message: str
    p_object_world: np.ndarray  # the object cloud placed at P* (turned by turn_deg about the base point)
    yaw_deg: float | None = None    # world (ENU) yaw of the gripper at release; None = yaw off (not planned)
    turn_deg: float = 0.0           # yaw_deg - the held yaw, in (-180, 180]
    yaw_reason: str = "held"        # held | turned_to_fit | aligned_with_container | turned_and_moved | kept | operator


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


# ---------------------------------------------------------------------------------------------
# The height maps below are all on the local crop around P_init, one value per cell, world z in
# metres:
#   seen_top_m      highest observed surface (the scene model's height map); NaN = never observed
#   collision_top_m what the object's prism must clear: seen_top_m, raised to the top of the space
#                   the camera did not see free when the scene model has visibility; -1e6 where
#                   nothing was observed (nothing to collide with)
#   support_top_m   what the object can rest on: seen_top_m, plus unseen cells filled from the lowest
#                   seen surface nearby (occlusions); NaN = no support known
@dataclass(frozen=True, eq=False)
class _Crop:
    seen_top_m: np.ndarray   # (rows, cols) float32
    col0: int                # height-map column of crop column 0
    row0: int                # height-map row of crop row 0
    mid_col: int             # crop column of P_init's cell
    mid_row: int             # crop row of P_init's cell

    @property
    def seen(self) -> np.ndarray:
        return ~np.isnan(self.seen_top_m)


@dataclass(frozen=True)
class _Tolerances:
    lift_m: float            # resting this much above P_init is still "at P_init"
    contact_m: float         # a cell this close below the rest height touches the object
    unseen_margin_m: float   # unseen space this close above a surface is not an obstacle
    rest_lift_m: float = 0.0  # P*.z above the marker's median depth when resting on its surface


@dataclass(frozen=True, eq=False)
class _Candidates:
    """Candidate offsets (cells) from P_init within the search radius, nearest first."""
    off_x: np.ndarray        # (m,) cells
    off_y: np.ndarray
    rows: np.ndarray         # (m,) crop rows / columns of the base point at each candidate
    cols: np.ndarray
    rest_z_m: np.ndarray     # (m,) float64 rest height of the base at each candidate
    known_frac: np.ndarray   # (m,) share of the footprint over cells with known support
    fp_dy: np.ndarray        # (k,) footprint cells relative to the base point's kernel cell
    fp_dx: np.ndarray
    half_ext_cells: float    # the footprint's smaller half extent (cells), >= 1


def _crop(hmap: HeightMap, p_init: np.ndarray, n: int, kernel: np.ndarray) -> _Crop:
    """Candidate offsets [-n, n] around P_init's cell, plus the kernel's reach."""
    cx, cy = (int(v) for v in hmap.cell_of(p_init[0], p_init[1]))
    mx, my = n + kernel.shape[1], n + kernel.shape[0]
    ny_, nx_ = hmap.shape
    seen_top_m = np.full((2 * my + 1, 2 * mx + 1), np.nan, np.float32)
    sx0, sy0 = cx - mx, cy - my
    a0, a1 = max(0, sx0), min(nx_, cx + mx + 1)
    b0, b1 = max(0, sy0), min(ny_, cy + my + 1)
    if a0 < a1 and b0 < b1:
        seen_top_m[b0 - sy0:b1 - sy0, a0 - sx0:a1 - sx0] = hmap.height[b0:b1, a0:a1]
    return _Crop(seen_top_m, sx0, sy0, mx, my)


def _tolerances(cfg: RefineConfig, noise_m: float, hmap: HeightMap | None = None,
                p_init: np.ndarray | None = None) -> _Tolerances:
    sigma = float(noise_m) if np.isfinite(noise_m) else 0.0
    wide = cfg.noise_sigmas * sigma
    # the rest lift: the measured scatter (0 on clean depth), at most the sensor's sigma at that range
    # (a window across two surfaces scatters more, and that is no sensor noise)
    lift = 0.0
    if hmap is not None and p_init is not None and hmap.sensor.common_frac > 0:
        z = hmap.camera_depth_m(p_init)
        cap = float(hmap.sensor.sigma_m(z)) if z is not None else sigma
        lift = cfg.rest_lift_sigmas * hmap.sensor.common_frac * min(sigma, cap)
    return _Tolerances(max(cfg.lift_tol_m, wide), max(cfg.contact_tol_m, wide), max(cfg.unseen_margin_m, wide), lift)


def _seen_or_floor(crop: _Crop) -> np.ndarray:
    """seen_top_m with never-observed cells at -1e6 (nothing to collide with there)."""
    return np.where(crop.seen, crop.seen_top_m, _NEG).astype(np.float32)


def _unseen_tops(hmap: HeightMap, crop: _Crop, z_init: float, tol: _Tolerances, cfg: RefineConfig,
                 obj_height_m: float, todo: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Per cell, the highest z (up to free_column_m above the marker's surface) the camera did not
    see free, NaN where the column was seen free. Cells within a margin above their observed surface
    are exempt (depth noise, and a ray grazing a surface sees little just above it).
    Second: per cell on the marker's surface, the top of an occluded band above the object's top
    (hidden behind something in front; see HeightMap.unseen_top_banded), NaN where there is none."""
    seen_m, known, c = crop.seen_top_m, crop.seen, hmap.cell_m
    lowest = float(np.nanmin(seen_m)) if known.any() else z_init
    # an empty cell's surface: its seen neighbours' (most empty cells are gaps between the
    # sub-sampled depth points), else the lowest seen nearby, else the lowest in the crop
    big = np.where(known, seen_m, np.float32(1e6)).astype(np.float32)
    near = cv2.erode(big, np.ones((5, 5), np.uint8))
    r_f = max(1, int(round(cfg.fill_radius_m / c)))
    wide = cv2.erode(big, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r_f + 1, 2 * r_f + 1)))
    surface_m = np.where(known, seen_m, np.where(near < 1e5, near, np.where(wide < 1e5, wide,
                                                                        min(lowest, z_init - cfg.max_drop_m))))
    # the exemption follows the highest surface seen in the cell or next to it: a cell whose
    # one sub-sampled reading is the floor, seen past a crate's open side, is still at the crate's top
    surface_m = np.maximum(surface_m, cv2.dilate(np.where(known, seen_m, _NEG).astype(np.float32), np.ones((3, 3), np.uint8)))
    exempt_to_m = surface_m.astype(np.float64) + tol.unseen_margin_m
    rows, cols = np.mgrid[0:seen_m.shape[0], 0:seen_m.shape[1]]
    if todo is None:
        todo = np.ones(seen_m.shape, bool)
    band = {}
    if cfg.occluded_band:
        # only over the marker's own seen surface: an object resting there has its whole volume
        # seen free below the band (a floor seen under a hidden table top is not this)
        on_surface = known & (np.abs(seen_m - z_init) <= tol.lift_m)
        band = dict(band_lo_m=z_init + obj_height_m + cfg.band_clear_m, band_cells=on_surface[todo],
                    occluder_clear_m=cfg.occluder_clear_m)
    top_w, band_w = hmap.unseen_top_banded(cols[todo] + crop.col0, rows[todo] + crop.row0, exempt_to_m[todo],
                                           z_init + tol.lift_m + cfg.free_column_m, cfg.visibility_step_m,
                                           z_fine=z_init + tol.lift_m + cfg.fine_column_m,
                                           fine_band_m=cfg.fine_column_m, levels_from_m=float(np.nanmin(exempt_to_m)),
                                           **band)
    top, band_top = np.full(seen_m.shape, np.nan), np.full(seen_m.shape, np.nan)
    top[todo], band_top[todo] = top_w, band_w
    return top, band_top


def _support_tops(hmap: HeightMap, crop: _Crop, unseen_top_m: np.ndarray | None, tol: _Tolerances,
                  cfg: RefineConfig, todo: np.ndarray | None = None) -> np.ndarray:
    """Occlusion: a bin's floor behind its near wall, the table behind an object, are unseen but
    continue the lower neighbouring surface. For *support* only, fill unseen cells within
    fill_radius_m of seen ones with the lowest seen height nearby; collision uses seen cells only,
    so no obstacle is ever invented or erased."""
    seen_m, known = crop.seen_top_m, crop.seen
    r_fill = int(round(cfg.fill_radius_m / hmap.cell_m))
    if r_fill <= 0:
        return seen_m
    k_fill = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r_fill + 1, 2 * r_fill + 1))
    low = cv2.erode(np.where(known, seen_m, np.float32(1e6)).astype(np.float32), k_fill)
    fill = (low < 1e5) & ~known
    if todo is not None:   # the cells outside it are not asked for (prepare, near_only)
        fill &= todo
    if unseen_top_m is not None and fill.any():
        # ...but not where the camera saw through that height (a point just below it is seen
        # free): beyond a table's edge nothing is there; behind a box or between the sub-sampled
        # depth points the ray ended on a surface instead
        fy_, fx_ = np.nonzero(fill)
        cxs, cys = hmap.cell_center(fx_ + crop.col0, fy_ + crop.row0)
        below = low[fy_, fx_].astype(np.float64) - tol.unseen_margin_m
        seen_through, _ = hmap.observed_free(np.stack([cxs, cys, below], 1))
        fill[fy_[seen_through], fx_[seen_through]] = False
    return np.where(known, seen_m, np.where(fill, low, np.nan)).astype(np.float32)


def _rest_heights(top_m: np.ndarray, kernel: np.ndarray, ax: int, ay: int) -> np.ndarray:
    """Rest height of the base at every crop cell: the highest top under the footprint there."""
    return cv2.dilate(top_m, kernel.astype(np.uint8), anchor=(ax, ay), borderType=cv2.BORDER_CONSTANT,
                      borderValue=float(_NEG))


def _candidates(crop: _Crop, collision_top_m: np.ndarray, support_top_m: np.ndarray, kernel: np.ndarray,
                ax: int, ay: int, n: int) -> _Candidates:
    rest = _rest_heights(collision_top_m, kernel, ax, ay)
    known_cnt = cv2.filter2D((~np.isnan(support_top_m)).astype(np.float32), -1, kernel.astype(np.float32),
                             anchor=(ax, ay), borderType=cv2.BORDER_CONSTANT)
    oy, ox = np.mgrid[-n:n + 1, -n:n + 1]
    d2 = ox ** 2 + oy ** 2
    inside = d2 <= n * n
    ox, oy, d2 = ox[inside], oy[inside], d2[inside]
    order = np.argsort(d2, kind="stable")
    ox, oy = ox[order], oy[order]
    ri, rj = crop.mid_row + oy, crop.mid_col + ox
    fy, fx = np.nonzero(kernel)
    fy, fx = fy - ay, fx - ax
    half_ext = max(1.0, float(min(np.abs(fx).max(), np.abs(fy).max())))
    return _Candidates(ox, oy, ri, rj, rest[ri, rj].astype(np.float64), known_cnt[ri, rj] / float(kernel.sum()),
                       fy, fx, half_ext)


def _support(cd: _Candidates, support_top_m: np.ndarray, idx: np.ndarray, tol: _Tolerances,
             cfg: RefineConfig) -> np.ndarray:
    """Support score per candidate (0 when unstable).

    Supported share of the observed footprint cells, zeroed when the touching cells' centroid is
    far from the base point: an object resting on one wall or edge tips over."""
    vals = support_top_m[cd.rows[idx, None] + cd.fp_dy[None, :], cd.cols[idx, None] + cd.fp_dx[None, :]]  # (m, k)
    obs = ~np.isnan(vals)
    touch = obs & (vals >= cd.rest_z_m[idx, None] - tol.contact_m)
    nt = touch.sum(1)
    frac = nt / np.maximum(1, obs.sum(1))
    cxm = (touch * cd.fp_dx[None, :]).sum(1) / np.maximum(1, nt)
    cym = (touch * cd.fp_dy[None, :]).sum(1) / np.maximum(1, nt)
    return np.where(np.hypot(cxm, cym) <= cfg.max_support_offset * cd.half_ext_cells, frac, 0.0)


def _contact_z(cd: _Candidates, crop: _Crop, i: int, tol: _Tolerances) -> float:
    """Median height of the seen cells the object touches at candidate i (robust to noise)."""
    vals = crop.seen_top_m[cd.rows[i] + cd.fp_dy, cd.cols[i] + cd.fp_dx]
    t = ~np.isnan(vals) & (vals >= cd.rest_z_m[i] - tol.contact_m)
    return float(np.median(vals[t])) if t.any() else float(cd.rest_z_m[i])


def _check_at_p_init(cd: _Candidates, crop: _Crop, z_init: float, cfg: RefineConfig) -> None:
    """off_surface when nothing observed, or nothing near P_init's height, lies under the object there."""
    rest0 = cd.rest_z_m[0]
    if cd.known_frac[0] < cfg.min_known_frac or rest0 <= float(_NEG) / 2:
        seen0 = float(np.mean(crop.seen[crop.mid_row + cd.fp_dy, crop.mid_col + cd.fp_dx]))
        raise StageFailure(Status.OFF_SURFACE, f"no observed surface under the object at P_init (only {seen0:.0%} of "
                                               "its footprint was seen by the scene camera): the point is off the "
                                               "mapped scene - pick a point on a surface the camera sees")
    if rest0 < z_init - cfg.max_drop_m:
        raise StageFailure(Status.OFF_SURFACE, f"nothing supports the object at P_init: the highest surface under it is "
                                               f"{(z_init - rest0) * 100:.0f} cm lower (the marker is on a vertical face or "
                                               "floats in the air) - pick a point on a horizontal surface")


def _nearest_supported(cd: _Candidates, support_top_m: np.ndarray, z_init: float, tol: _Tolerances,
                       cfg: RefineConfig) -> tuple[int, float] | None:
    """The nearest candidate that rests no higher than P_init + lift tolerance, supported; None if none."""
    cand = np.nonzero((cd.rest_z_m <= z_init + tol.lift_m) & (cd.known_frac >= cfg.min_known_frac)
                      & (cd.rest_z_m > float(_NEG) / 2))[0]
    for chunk in np.array_split(cand, max(1, len(cand) // 64)) if len(cand) else []:
        fr = _support(cd, support_top_m, chunk, tol, cfg)
        good = np.nonzero(fr >= cfg.min_support_frac)[0]
        if len(good):
            return int(chunk[good[0]]), fr[good[0]]
    return None


def _no_free_point(cd: _Candidates, crop: _Crop, kernel: np.ndarray, ax: int, ay: int, sup0: float, z_init: float,
                   tol: _Tolerances, has_unseen: bool, cell_m: float, cfg: RefineConfig, note: str = "") -> StageFailure:
    rest0 = cd.rest_z_m[0]
    why = "lifted" if rest0 > z_init + tol.lift_m else "unsupported"
    hidden = ""
    if has_unseen:
        # rest heights from the observed surfaces alone (what the map said before visibility)
        rest_seen = _rest_heights(_seen_or_floor(crop), kernel, ax, ay)[cd.rows, cd.cols].astype(np.float64)
        if rest0 > z_init + tol.lift_m and rest_seen[0] <= z_init + tol.lift_m:
            why = "lifted out of space the camera did not see"
        hidden = _hidden_note(cd, rest_seen, z_init, tol, cell_m, cfg)
    return StageFailure(Status.NO_COLLISION_FREE_POINT,
                        f"no collision-free, supported spot for the object within {cfg.search_radius_m * 100:.0f} cm "
                        f"of the marker (at the marker it would be {why}: resting "
                        f"{(rest0 - z_init) * 100:+.1f} cm from P_init, {sup0:.0%} supported){hidden}{note} - "
                        "choose another point")


def _hidden_note(cd: _Candidates, rest_seen: np.ndarray, z_init: float, tol: _Tolerances, cell_m: float,
                 cfg: RefineConfig) -> str:
    """Why the search found nothing, when spots that look free were all in unseen space."""
    cand = np.nonzero((rest_seen <= z_init + tol.lift_m) & (cd.rest_z_m > z_init + tol.lift_m)
                      & (cd.known_frac >= cfg.min_known_frac) & (rest_seen > float(_NEG) / 2))[0]
    if not len(cand):
        return ""
    i = int(cand[0])
    if i == 0:
        return ("; the space above the object at the marker is where the scene camera could not see (hidden "
                "behind something nearer), so the descent there is not known to be free")
    dz = (rest_seen[i] - z_init) * 100
    return (f"; the nearest spot that looks free, {np.hypot(cd.off_x[i], cd.off_y[i]) * cell_m * 100:.1f} cm away and "
            f"{abs(dz):.0f} cm {'below' if dz < 0 else 'above'} the marker's surface, is where the scene camera could "
            "not see (hidden behind something nearer), so the space above it is unknown")


@dataclass(frozen=True, eq=False)
class Prepared:
    """What refinement computes once per P_init, before any footprint is tried: the local crop and
    its collision / support maps (the expensive visibility work), shared by every yaw tried."""
    p_init: np.ndarray
    crop: _Crop
    tol: _Tolerances
    collision_top_m: np.ndarray
    support_top_m: np.ndarray
    unseen_top_m: np.ndarray | None
    band_top_m: np.ndarray | None
    n: int                    # search radius in cells
    cell_m: float
    near_only: bool = False   # the maps are right only under a footprint at P_init (prepare)


def prepare(obj: ObjectGeometry, p_init_world: np.ndarray, hmap: HeightMap, cfg: RefineConfig, noise_m: float,
            kernel: np.ndarray, near_only: bool = False) -> Prepared:
    """The crop reaches the search radius plus `kernel`'s size on each side. near_only: the
    visibility work only for the cells a footprint of `kernel` at P_init can cover - enough for
    the verdict at the marker (fits_at_marker, its result, exactly as with the whole crop), ~1/5 of
    the cost; the search needs prepare() again without it (Prepared.near_only says which)."""
    p_init = np.asarray(p_init_world, float)
    z_init = p_init[2]
    n = int(np.ceil(cfg.search_radius_m / hmap.cell_m))
    crop = _crop(hmap, p_init, n, kernel)
    tol = _tolerances(cfg, noise_m, hmap, p_init)
    if cfg.visibility and getattr(hmap, "has_visibility", False):
        # a noisy sensor cannot see the space just above a far surface free (sigma ~ z^2): the
        # exemption above each surface covers that band (Kinect at 2.5 m: ~6.5 cm)
        band = hmap.surface_band_m(p_init)
        if band > tol.unseen_margin_m:
            tol = _Tolerances(tol.lift_m, tol.contact_m, band, tol.rest_lift_m)
    # Visibility: the highest space in each column that the camera did not see free acts as an
    # obstacle, so "lift until free" also lifts out of shadows.
    unseen_top_m = band_top_m = None
    todo = None
    if near_only:   # the cells within the kernel's size of P_init: its footprint wherever its anchor is
        rows, cols = np.mgrid[0:crop.seen_top_m.shape[0], 0:crop.seen_top_m.shape[1]]
        w = max(kernel.shape)
        todo = (np.abs(rows - crop.mid_row) <= w) & (np.abs(cols - crop.mid_col) <= w)
    collision_top_m = _seen_or_floor(crop)
    if cfg.visibility and getattr(hmap, "has_visibility", False):
        unseen_top_m, band_top_m = _unseen_tops(hmap, crop, z_init, tol, cfg, obj.height_m, todo)
        collision_top_m = np.where(np.isnan(unseen_top_m), collision_top_m,
                                   np.maximum(collision_top_m, unseen_top_m.astype(np.float32))).astype(np.float32)
    support_top_m = _support_tops(hmap, crop, unseen_top_m, tol, cfg, todo)
    return Prepared(p_init, crop, tol, collision_top_m, support_top_m, unseen_top_m, band_top_m, n, hmap.cell_m,
                    near_only)


def fits_at_marker(cd: _Candidates, pr: Prepared, cfg: RefineConfig) -> tuple[bool, float]:
    """(rests at P_init - not lifted, supported -, support share there)."""
    sup0 = _support(cd, pr.support_top_m, np.array([0]), pr.tol, cfg)[0]
    return bool(cd.rest_z_m[0] <= pr.p_init[2] + pr.tol.lift_m and sup0 >= cfg.min_support_frac), float(sup0)


def refine(obj: ObjectGeometry, p_init_world: np.ndarray, hmap: HeightMap,
           cfg: RefineConfig = RefineConfig(), noise_m: float = 0.0) -> Refinement:
    """noise_m: depth noise (1 sigma, metres) on the marker's surface, from the grounding stage.
    The object keeps its held yaw (refine_yaw.refine_with_yaw also turns it)."""
    kernel, ax, ay = footprint_kernel(obj, hmap.cell_m, cfg.footprint_margin_m)
    pr = prepare(obj, p_init_world, hmap, cfg, noise_m, kernel, near_only=True)
    cd = _candidates(pr.crop, pr.collision_top_m, pr.support_top_m, kernel, ax, ay, pr.n)
    fits, sup0 = fits_at_marker(cd, pr, cfg)
    _check_at_p_init(cd, pr.crop, pr.p_init[2], cfg)
    if fits:
        return result(obj, pr, cd, 0, sup0, False, cfg)
    pr = prepare(obj, p_init_world, hmap, cfg, noise_m, kernel)   # the search needs the whole crop
    cd = _candidates(pr.crop, pr.collision_top_m, pr.support_top_m, kernel, ax, ay, pr.n)
    found = _nearest_supported(cd, pr.support_top_m, pr.p_init[2], pr.tol, cfg)
    if found is None:
        raise no_free_point(pr, cd, kernel, ax, ay, sup0, cfg)
    return result(obj, pr, cd, found[0], found[1], True, cfg)


def no_free_point(pr: Prepared, cd: _Candidates, kernel: np.ndarray, ax: int, ay: int, sup0: float, cfg: RefineConfig,
                  note: str = "") -> StageFailure:
    return _no_free_point(cd, pr.crop, kernel, ax, ay, sup0, pr.p_init[2], pr.tol, pr.unseen_top_m is not None,
                          pr.cell_m, cfg, note)


def result(obj: ObjectGeometry, pr: Prepared, cd: _Candidates, best: int, frac: float, searched: bool,
           cfg: RefineConfig) -> Refinement:
    return _result(obj, pr.p_init, cd, pr.crop, best, frac, searched, pr.tol, pr.unseen_top_m is not None, pr.cell_m,
                   pr.band_top_m, cfg.band_clear_m)


def _band_note(cd: _Candidates, band_top_m: np.ndarray | None, i: int, z_star: float, z_band_lo: float) -> str:
    """The message's note when the column over the footprint at candidate i has an occluded band."""
    if band_top_m is None:
        return ""
    tops = band_top_m[cd.rows[i] + cd.fp_dy, cd.cols[i] + cd.fp_dx]
    if not np.isfinite(tops).any():
        return ""
    share = float(np.mean(np.isfinite(tops)))
    return (f"; the surface is seen only in part: over {share:.0%} of the footprint the column "
            f"{(z_band_lo - z_star) * 100:.0f}-{(np.nanmax(tops) - z_star) * 100:.0f} cm above it is hidden behind "
            "something in front of it, while the surface and the space up to the object's top were seen free "
            "(only something hanging over the spot could be there)")


def _result(obj: ObjectGeometry, p_init: np.ndarray, cd: _Candidates, crop: _Crop, best: int, frac: float,
            searched: bool, tol: _Tolerances, has_unseen: bool, cell_m: float,
            band_top_m: np.ndarray | None = None, band_clear_m: float = 0.0) -> Refinement:
    z_init = p_init[2]
    dx, dy = cd.off_x[best] * cell_m, cd.off_y[best] * cell_m
    z_star = _contact_z(cd, crop, best, tol)
    if not searched and abs(z_star - z_init) <= tol.contact_m:
        # resting on the marker's own surface: its median depth beats a max of cells, lifted by the
        # error its readings share (the max of cells is biased up already)
        z_star = z_init + tol.rest_lift_m
    p_star = np.array([p_init[0] + dx, p_init[1] + dy, z_star])
    msg = ("placed at the marker" if not searched else
           f"moved {np.hypot(dx, dy) * 100:.1f} cm sideways to the nearest collision-free, supported spot")
    msg += _band_note(cd, band_top_m, best, z_star, z_init + obj.height_m + band_clear_m)
    if abs(z_star - z_init) > obj.height_m:
        # another surface: allowed only because the column down to it was seen free (unseen space
        # lifts the rest height); say so, it is not where the marker was
        where = f"{abs(z_star - z_init) * 100:.0f} cm {'below' if z_star < z_init else 'above'} the marker's"
        msg += f", on another surface {where} (the camera saw the space down to it free)"
        if not has_unseen:
            raise StageFailure(Status.NO_COLLISION_FREE_POINT,
                               f"the nearest free, supported spot is on another surface {where}, and the scene model "
                               "has no visibility to tell whether the column down to it is free - choose another point")
    return Refinement(p_star_world=p_star, offset_m=p_star - p_init, support_frac=float(frac),
                      known_frac=float(cd.known_frac[best]), searched=searched, n_candidates=int(len(cd.rest_z_m)),
                      message=msg, p_object_world=obj.p_world + (p_star - obj.base_point_world))
