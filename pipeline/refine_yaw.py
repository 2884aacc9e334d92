"""Refinement over yaw (issue #23): a long object that does not fit where it is told to go at the
yaw it is held at may fit turned - a top-down approach can yaw the gripper freely before descending.

The expensive part of refinement (the crop's collision and support maps, with the visibility
test) depends on P_init only; every turned footprint reuses it (refine.prepare). At the marker a
footprint is tried by gathering the maps under its cells (no dilation); the lateral search
dilates the maps once per turned footprint.

Candidate turns: every yaw_step_deg over the whole circle (half of it for a footprint that is the
same turned 180 deg, a quarter for one the same turned 90 deg; none for a round one), plus finer
ones (yaw_fine_deg within yaw_fine_span_deg) where the footprint's principal axes line up with
the free space: around the coarse turns whose footprint overlaps the obstacles at the marker the
least, and around the turns aligning its long axis with the container's.

Choice, in order:
  1. the held yaw when the object fits at the marker (exactly refine.refine's result);
  2. else the smallest turn that fits at the marker - in a container (a floor walled around) the
     turn that aligns the footprint's long axis with the container's long axis when that fits
     ("across" in the instruction: perpendicular to it);
  3. else the nearest supported collision-free spot over all candidate turns (distance first, then
     the smaller turn); none -> no_collision_free_point.
"No turning" words in the instruction keep the held yaw (refine.refine's result); an operator's
yaw (yaw_deg=, the console's override) is taken as given: at the marker when it fits there, else the
nearest spot at that yaw. Yaws are world ENU degrees about +z; the held yaw is RefineConfig.held_yaw_deg.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, replace

import cv2
import numpy as np

from .errors import StageFailure
from .objects import ObjectGeometry
from .refine import (Prepared, RefineConfig, Refinement, _Candidates, _candidates, _check_at_p_init,
                     _nearest_supported, fits_at_marker, footprint_kernel, no_free_point, prepare, refine, result)
from .scene_model import HeightMap

_KEEP = re.compile(r"\b(without turning|do(?:n't| not) (?:turn|rotate)|as it is held|keep (?:its|the) "
                   r"(?:orientation|heading|yaw)|same orientation)\b", re.I)
_ACROSS = re.compile(r"\b(across|crosswise|sideways|perpendicular)\b", re.I)


def yaw_preference(instruction: str | None) -> str | None:
    """"keep" (no turning), "across" (perpendicular to a container's long axis) or None (default: along)."""
    if not instruction:
        return None
    if _KEEP.search(instruction):
        return "keep"
    if _ACROSS.search(instruction):
        return "across"
    return None


def wrap_deg(a: float) -> float:
    """Angle in (-180, 180]."""
    a = float(a) % 360.0
    return a - 360.0 if a > 180.0 else a


@dataclass(frozen=True, eq=False)
class _Turned:
    turn_deg: float
    kernel: np.ndarray
    ax: int
    ay: int
    fy: np.ndarray        # footprint cells relative to the base point's cell
    fx: np.ndarray


def _hull_rel(obj: ObjectGeometry) -> np.ndarray:
    rel = obj.p_world[:, :2] - obj.base_point_world[:2]
    return cv2.convexHull(rel.astype(np.float32)).reshape(-1, 2).astype(np.float64)


_DISK = np.array([[np.cos(a), np.sin(a)] for a in np.linspace(0, 2 * np.pi, 16, endpoint=False)]) / np.cos(np.pi / 16)


def _grown(hull: np.ndarray, margin_m: float) -> np.ndarray:
    """The hull grown by margin_m (Minkowski sum with a circumscribed 16-gon: contains the disk at any turn)."""
    if margin_m <= 0:
        return hull
    pts = (hull[:, None, :] + margin_m * _DISK[None]).reshape(-1, 2).astype(np.float32)
    return cv2.convexHull(pts).reshape(-1, 2).astype(np.float64)


def _turned_kernel(grown: np.ndarray, turn_deg: float, cell_m: float) -> _Turned:
    """The footprint kernel of the grown hull turned about the base point: any cell it touches
    (rasterised at 4x, as refine.footprint_kernel)."""
    c, s = np.cos(np.radians(turn_deg)), np.sin(np.radians(turn_deg))
    h = grown @ np.array([[c, s], [-s, c]])
    half = np.ceil((np.abs(h).max(axis=0) + cell_m) / cell_m).astype(int)
    kw, kh, ss = 2 * half[0] + 1, 2 * half[1] + 1, 4
    big = np.zeros((kh * ss, kw * ss), np.uint8)
    cv2.fillConvexPoly(big, np.round((h / cell_m + half + 0.5) * ss).astype(np.int32), 255)
    k = cv2.resize(big, (kw, kh), interpolation=cv2.INTER_AREA) > 0
    if not k.any():
        k[half[1], half[0]] = True
    fy, fx = np.nonzero(k)
    return _Turned(turn_deg, k, int(half[0]), int(half[1]), fy - half[1], fx - half[0])


def _same(a: _Turned, b: _Turned) -> bool:
    """The two footprints cover (nearly) the same cells around the base point."""
    sa, sb = set(zip(a.fy.tolist(), a.fx.tolist())), set(zip(b.fy.tolist(), b.fx.tolist()))
    return len(sa & sb) >= 0.9 * len(sa | sb)


def _long_axis_deg(fy: np.ndarray, fx: np.ndarray) -> tuple[float, float]:
    """(direction of the cells' long axis in the world x-y plane, deg in (-90, 90]; elongation sqrt(l1/l2))."""
    x, y = fx - fx.mean(), fy - fy.mean()
    cxx, cyy, cxy = float(np.mean(x * x)), float(np.mean(y * y)), float(np.mean(x * y))
    ang = 0.5 * np.degrees(np.arctan2(2 * cxy, cxx - cyy))
    tr, det = cxx + cyy, cxx * cyy - cxy * cxy
    disc = np.sqrt(max(tr * tr / 4 - det, 0.0))
    l1, l2 = tr / 2 + disc, max(tr / 2 - disc, 1e-9)
    return float(wrap_deg(ang) if ang > -90 else ang + 180), float(np.sqrt(l1 / l2))


def _period_deg(hull: np.ndarray, cell_m: float, cfg: RefineConfig) -> float:
    """The turn after which the footprint repeats: 360, 180, 90, or 0 (round: turning never helps)."""
    g = _grown(hull, cfg.footprint_margin_m)
    k0 = _turned_kernel(g, 0.0, cell_m)
    if _same(k0, _turned_kernel(g, 90.0, cell_m)):
        return 0.0 if _same(k0, _turned_kernel(g, 45.0, cell_m)) else 90.0
    return 180.0 if _same(k0, _turned_kernel(g, 180.0, cell_m)) else 360.0


def _in_period(t: float, period: float) -> float:
    """t mapped into (-period/2, period/2]."""
    t = float(t) % period
    return t - period if t > period / 2 else t


def _coarse_turns(period: float, step: float) -> list[float]:
    n = int(round(period / step))
    ts = {_in_period(i * period / n, period) for i in range(1, n)}
    return sorted(ts, key=lambda t: (abs(t), -t))


def _at_marker(pr: Prepared, tk: _Turned, cfg: RefineConfig) -> tuple[_Candidates, int]:
    """The one-candidate (P_init) set of a turned footprint, and its cells above the lift tolerance."""
    cr = pr.crop
    rows, cols = cr.mid_row + tk.fy, cr.mid_col + tk.fx
    col = pr.collision_top_m[rows, cols]
    rest0 = float(col.max())
    known = float(np.mean(~np.isnan(pr.support_top_m[rows, cols])))
    half_ext = max(1.0, float(min(np.abs(tk.fx).max(), np.abs(tk.fy).max())))
    cd = _Candidates(np.array([0]), np.array([0]), np.array([cr.mid_row]), np.array([cr.mid_col]),
                     np.array([rest0]), np.array([known]), tk.fy, tk.fx, half_ext)
    return cd, int(np.count_nonzero(col > pr.p_init[2] + pr.tol.lift_m))


def _fits(pr: Prepared, cd: _Candidates, cfg: RefineConfig) -> tuple[bool, float]:
    ok, sup = fits_at_marker(cd, pr, cfg)
    ok = ok and cd.known_frac[0] >= cfg.min_known_frac and cd.rest_z_m[0] >= pr.p_init[2] - cfg.max_drop_m
    return ok, sup


def _container_axis_deg(pr: Prepared, cfg: RefineConfig) -> float | None:
    """Long axis (deg) of the space around the marker when walls enclose it (a bin, a tray), else None.
    Walls: cells rising above the marker's surface (seen, or unseen space), small gaps closed."""
    cr, z0 = pr.crop, pr.p_init[2]
    wall = (pr.collision_top_m > z0 + max(pr.tol.lift_m, 0.012)).astype(np.uint8)
    wall = cv2.morphologyEx(wall, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5)))
    _, lab = cv2.connectedComponents(1 - wall, connectivity=4)
    if wall[cr.mid_row, cr.mid_col]:
        return None
    mine = lab == lab[cr.mid_row, cr.mid_col]
    if mine[0, :].any() or mine[-1, :].any() or mine[:, 0].any() or mine[:, -1].any():
        return None   # runs out of the crop: an open surface
    fy, fx = np.nonzero(mine)
    ang, elong = _long_axis_deg(fy, fx)
    return ang if elong >= 1.3 else None


def refine_with_yaw(obj: ObjectGeometry, p_init_world: np.ndarray, hmap: HeightMap,
                    cfg: RefineConfig = RefineConfig(), noise_m: float = 0.0,
                    instruction: str | None = None, yaw_deg: float | None = None) -> Refinement:
    """refine.refine, turning the object when it does not fit at its held yaw (module docstring).
    yaw_deg: the operator's world yaw (an override): that yaw only, at the marker or the nearest spot."""
    if not cfg.yaw:
        return refine(obj, p_init_world, hmap, cfg, noise_m)
    held = _held(cfg)
    c, m = hmap.cell_m, cfg.footprint_margin_m
    kernel, ax, ay = footprint_kernel(obj, c, m)
    hull = _hull_rel(obj)
    # one crop for every turned footprint: the held footprint's when that reaches far enough (the
    # maps, and so the held yaw's verdict, then are exactly refine.refine's), else a wider one
    reach = int(np.ceil((np.hypot(*np.abs(hull).max(axis=0)) + m) / c)) + 2
    crop_kernel = kernel if reach <= min(kernel.shape) else np.ones((reach, reach), bool)
    # the held yaw at the marker first, from the maps under that footprint only (most placements
    # end here); anything further needs the whole crop
    pr = prepare(obj, p_init_world, hmap, cfg, noise_m, crop_kernel, near_only=yaw_deg is None)
    cd0 = _candidates(pr.crop, pr.collision_top_m, pr.support_top_m, kernel, ax, ay, pr.n)
    fits0, sup0 = fits_at_marker(cd0, pr, cfg)
    _check_at_p_init(cd0, pr.crop, pr.p_init[2], cfg)
    if yaw_deg is None and fits0:
        return held(result(obj, pr, cd0, 0, sup0, False, cfg), "held")
    if pr.near_only:
        pr = prepare(obj, p_init_world, hmap, cfg, noise_m, crop_kernel)
        cd0 = _candidates(pr.crop, pr.collision_top_m, pr.support_top_m, kernel, ax, ay, pr.n)
    if yaw_deg is not None:
        if not np.isfinite(yaw_deg):
            raise ValueError(f"yaw_deg must be a finite angle, got {yaw_deg!r}")
        return _operator_yaw(obj, pr, cd0, (kernel, ax, ay, sup0, fits0), hull, wrap_deg(yaw_deg - cfg.held_yaw_deg), cfg)
    if fits0:
        return held(result(obj, pr, cd0, 0, sup0, False, cfg), "held")
    pref = yaw_preference(instruction)
    period = _period_deg(hull, c, cfg)
    if pref == "keep" or period == 0.0:
        return held(refine(obj, p_init_world, hmap, cfg, noise_m), "kept" if pref == "keep" else "held")
    tr = _Trials(pr, hull, cfg)
    axis = _container_axis_deg(pr, cfg)
    want = None if axis is None else axis + (90.0 if pref == "across" else 0.0)
    # in a container the turns along its axis come first and usually fit: then no coarse pass
    chosen = None if want is None else _fit_at_marker(tr, _aligned_turns(tr, period, cfg, want), cfg, want)
    if chosen is None:
        turns = _candidate_turns(tr, period, cfg, want)
        chosen = _fit_at_marker(tr, turns, cfg, want)
    if chosen is not None:
        t, cd, sup, reason = chosen
        return _turned_result(obj, pr, cd, 0, sup, False, t, reason, cfg)
    best = _nearest_over_turns(pr, cd0, tr, turns, cfg)
    if best is None:
        raise no_free_point(pr, cd0, kernel, ax, ay, sup0, cfg, note=f" at any of {len(turns) + 1} yaws tried")
    t, cd, i, frac = best
    if t == 0.0:
        return held(result(obj, pr, cd0, i, frac, True, cfg), "held")
    return _turned_result(obj, pr, cd, i, frac, True, t, "turned_and_moved", cfg)


def _operator_yaw(obj: ObjectGeometry, pr: Prepared, cd0: _Candidates, held0, hull: np.ndarray, turn: float,
                  cfg: RefineConfig) -> Refinement:
    """The operator's yaw: the object turned by `turn`, at the marker when it fits, else the nearest
    supported spot at that yaw (reason "operator"); none -> no_collision_free_point."""
    kernel, ax, ay, sup0, fits0 = held0
    if abs(turn) < 1e-6:
        if fits0:
            return replace(result(obj, pr, cd0, 0, sup0, False, cfg), yaw_deg=wrap_deg(cfg.held_yaw_deg), yaw_reason="operator")
        f = _nearest_supported(cd0, pr.support_top_m, pr.p_init[2], pr.tol, cfg)
        if f is None:
            raise no_free_point(pr, cd0, kernel, ax, ay, sup0, cfg,
                                note=f" at the yaw asked for ({wrap_deg(cfg.held_yaw_deg):.1f} deg world, the held yaw)")
        return replace(result(obj, pr, cd0, f[0], f[1], True, cfg), yaw_deg=wrap_deg(cfg.held_yaw_deg), yaw_reason="operator")
    tr = _Trials(pr, hull, cfg)
    cd, _, ok, sup = tr.at_marker(turn)
    if ok:
        return _turned_result(obj, pr, cd, 0, sup, False, turn, "operator", cfg)
    tk = tr.kernel(turn)
    cd = _candidates(pr.crop, pr.collision_top_m, pr.support_top_m, tk.kernel, tk.ax, tk.ay, pr.n)
    f = _nearest_supported(cd, pr.support_top_m, pr.p_init[2], pr.tol, cfg)
    if f is None:   # what it says of "at the marker" is of the footprint turned so, not the held one
        raise no_free_point(pr, cd, tk.kernel, tk.ax, tk.ay, sup, cfg,
                            note=f" at the yaw asked for ({wrap_deg(cfg.held_yaw_deg + turn):.1f} deg world, turned {turn:+.0f} deg)")
    return _turned_result(obj, pr, cd, f[0], f[1], True, turn, "operator", cfg)


def _held(cfg: RefineConfig):
    def mark(r: Refinement, reason: str) -> Refinement:
        return replace(r, yaw_deg=wrap_deg(cfg.held_yaw_deg), turn_deg=0.0, yaw_reason=reason)
    return mark


class _Trials:
    """Turned footprints and their verdict at the marker, made when first asked for."""

    def __init__(self, pr: Prepared, hull: np.ndarray, cfg: RefineConfig):
        self.pr, self.cfg = pr, cfg
        self.grown = _grown(hull, cfg.footprint_margin_m)
        self._k: dict[float, _Turned] = {}
        self._m: dict[float, tuple[_Candidates, int, bool, float]] = {}

    @property
    def long_axis_deg(self) -> float:
        """The held footprint's long axis (deg, world x-y)."""
        if "axis" not in self.__dict__:
            k = self.kernel(0.0)
            self.__dict__["axis"] = _long_axis_deg(k.fy, k.fx)[0]
        return self.__dict__["axis"]

    def kernel(self, t: float) -> _Turned:
        if t not in self._k:
            self._k[t] = _turned_kernel(self.grown, t, self.pr.cell_m)
        return self._k[t]

    def at_marker(self, t: float) -> tuple[_Candidates, int, bool, float]:
        """(one-candidate set, cells over the lift tolerance, fits, support)."""
        if t not in self._m:
            cd, over = _at_marker(self.pr, self.kernel(t), self.cfg)
            ok, sup = _fits(self.pr, cd, self.cfg)
            self._m[t] = (cd, over, ok, sup)
        return self._m[t]


def _candidate_turns(tr: _Trials, period: float, cfg: RefineConfig, want_axis: float | None) -> list[float]:
    """Coarse turns, then finer ones near the turns where the footprint lines up with the free space;
    nearest first (the held yaw, turn 0, is not among them)."""
    coarse = _coarse_turns(period, cfg.yaw_step_deg)
    ring = sorted([0.0, *coarse])
    over = {t: tr.at_marker(t)[1] for t in ring}
    centres = [t for i, t in enumerate(ring) if over[t] <= over[ring[i - 1]] and over[t] <= over[ring[(i + 1) % len(ring)]]]
    if want_axis is not None:
        obj_axis = tr.long_axis_deg
        centres += [_in_period(want_axis - obj_axis + k * 180.0, period) for k in (0, 1)]
    out = set(coarse)
    n_fine = int(round(cfg.yaw_fine_span_deg / cfg.yaw_fine_deg))
    for ctr in centres:
        out |= {round(_in_period(ctr + k * cfg.yaw_fine_deg, period), 3) for k in range(-n_fine, n_fine + 1)}
    out.discard(0.0)
    return sorted(out, key=lambda t: (abs(t), -t))


def _aligned_turns(tr: _Trials, period: float, cfg: RefineConfig, want_axis: float) -> list[float]:
    """The fine turns around the two that put the footprint's long axis along want_axis."""
    n_fine = int(round(cfg.yaw_fine_span_deg / cfg.yaw_fine_deg))
    out = {round(_in_period(want_axis - tr.long_axis_deg + k * 180.0 + j * cfg.yaw_fine_deg, period), 3)
           for k in (0, 1) for j in range(-n_fine, n_fine + 1)}
    out.discard(0.0)
    return sorted(out, key=lambda t: (abs(t), -t))


def _fit_at_marker(tr: _Trials, turns: list[float], cfg: RefineConfig, want_axis: float | None):
    """(turn, its one-candidate set, support, reason) of the chosen turn that fits at the marker, or None."""
    if want_axis is not None:
        obj_axis = tr.long_axis_deg

        def misalign(t: float) -> float:   # the footprint's long axis turns with it
            return abs(_in_period(obj_axis + t - want_axis, 180.0))
        # footprint axes come from cells: alignments within a fine step are equal, the smaller turn wins
        near = sorted((t for t in turns if misalign(t) <= cfg.yaw_step_deg / 2),
                      key=lambda t: (round(misalign(t) / cfg.yaw_fine_deg), abs(t)))
        for t in near:
            cd, _, ok, sup = tr.at_marker(t)
            if ok:
                return t, cd, sup, "aligned_with_container"
    for t in turns:
        cd, _, ok, sup = tr.at_marker(t)
        if ok:
            return t, cd, sup, "turned_to_fit"
    return None


def _nearest_over_turns(pr: Prepared, cd0: _Candidates, tr: _Trials, turns: list[float], cfg: RefineConfig):
    """(turn, candidates, index, support) of the nearest supported spot over the held yaw and all turns."""
    z0 = pr.p_init[2]
    best, key = None, None
    for t in [0.0, *turns]:
        if t == 0.0:
            cd = cd0
        else:
            tk = tr.kernel(t)
            cd = _candidates(pr.crop, pr.collision_top_m, pr.support_top_m, tk.kernel, tk.ax, tk.ay, pr.n)
        f = _nearest_supported(cd, pr.support_top_m, z0, pr.tol, cfg)
        if f is None:
            continue
        k = (int(cd.off_x[f[0]] ** 2 + cd.off_y[f[0]] ** 2), abs(t))
        if key is None or k < key:
            best, key = (t, cd, f[0], f[1]), k
    return best


def _turned_result(obj: ObjectGeometry, pr: Prepared, cd: _Candidates, i: int, frac: float, searched: bool,
                   turn_deg: float, reason: str, cfg: RefineConfig) -> Refinement:
    c, s = np.cos(np.radians(turn_deg)), np.sin(np.radians(turn_deg))
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    b = obj.base_point_world
    turned = replace(obj, p_world=(obj.p_world - b) @ R.T + b)
    r = result(turned, pr, cd, i, frac, searched, cfg)
    yaw = wrap_deg(cfg.held_yaw_deg + turn_deg)
    why = {"turned_to_fit": "the smallest turn that fits there",
           "aligned_with_container": "along the container's long axis",
           "turned_and_moved": "it fits at no yaw at the marker", "operator": "the operator's yaw"}[reason]
    msg = f"turned {turn_deg:+.1f} deg (yaw {yaw:.1f} deg world, {why}); " + r.message
    return replace(r, message=msg, yaw_deg=yaw, turn_deg=wrap_deg(turn_deg), yaw_reason=reason)
