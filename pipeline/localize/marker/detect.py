"""`detect_marker`: the stages in their order - register the edit onto the input grid, fit its
colours, find the dot candidates, test what else changed, and hand the evidence to the verdict.
Two pieces of work run beside the main line on one side thread: the margin dots (the raw edit
only) and, when it will almost surely be needed, the local-warp test's flow."""
from __future__ import annotations

import os
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, replace

import cv2
import numpy as np

from ..registration import Registration, apply_warp, coverage_mask, register_edit
from .candidates import drop_moved_green, find_blobs, merge_close
from .change import border_px, changed_regions, dot_zone, intensity_changed, regions_to_input_px
from .colour import fit_colour
from .config import MarkerConfig, registration_config
from .local_warp import differing, flow_early, flow_input, local_warp_flow, structure_changed
from .margin import margin_dots, margin_wins, near_uncovered
from .masks import close3, green_change, neon_mask
from .prepared import PreparedInput, check_image
from .result import MarkerDetection, public_blob
from .verdict import Evidence, verdict


def warp_reach_px(warp: np.ndarray | None, w: int, h: int) -> float:
    """How far the registration moves the image corners (px): the band it fills from outside."""
    if warp is None:
        return 0.0
    corners = np.array([[0, 0, 1], [w - 1, 0, 1], [0, h - 1, 1], [w - 1, h - 1, 1]], float)
    return float(np.abs(corners @ warp.T - corners[:, :2]).max())


_SIDE_THREAD: dict[int, ThreadPoolExecutor] = {}


def _side_thread() -> ThreadPoolExecutor:
    """One thread per process for the work detect_marker does beside its main line (the margin dots,
    the early local-warp flow); a forked child gets its own: the parent's thread does not exist there."""
    pid = os.getpid()
    if pid not in _SIDE_THREAD:
        _SIDE_THREAD.clear()
        _SIDE_THREAD[pid] = ThreadPoolExecutor(1, thread_name_prefix="marker-side")
    return _SIDE_THREAD[pid]


@dataclass
class _Registered:
    reg: Registration
    registered: np.ndarray               # the edit on the input grid
    covered: np.ndarray | None           # input pixels the edit shows (None: all that matter)
    margin: Future | None                # the margin dots, on the side thread


def _register(prep: PreparedInput, edited: np.ndarray, cfg: MarkerConfig) -> _Registered:
    h, w = prep.rgb.shape[:2]
    resized, reg = register_edit(prep.grey, edited, registration_config(cfg))
    warp = reg.warp
    registered = apply_warp(resized, warp, reframed=reg.reframed, edited=edited, size=(w, h))
    # what the edit shows of the input: the part the warp maps onto the edit (on the fast path all
    # but a band that replicated edge pixels fill; a zoom of 10 % makes that band ~60 px wide)
    covered = coverage_mask(warp, w, h) if reg.reframed or warp_reach_px(warp, w, h) > 1.0 else None
    # dots where the edit shows no input: the raw edit only, so on the second thread meanwhile
    margin = (_side_thread().submit(margin_dots, edited, warp, w, h, cfg, h * w)
              if reg.reframed and reg.coverage is not None else None)
    return _Registered(reg, registered, covered, margin)


@dataclass
class _Colours:
    o_s: np.ndarray                      # the input at the analysis size
    r_s: np.ndarray                      # the registered edit at the analysis size
    neon_e: np.ndarray                   # the registered edit's marker-coloured pixels (uint8, input grid)
    cov_any: np.ndarray | None           # what the edit shows, eroded (analysis size)
    cov_s: np.ndarray | None             # ...after a re-framing only (the tests' mask)
    colour_M: np.ndarray                 # the colour fit, edit -> original (3x4)
    normalised: np.ndarray               # r_s colour-fitted


def _fit_colours(prep: PreparedInput, r: _Registered, cfg: MarkerConfig) -> _Colours:
    """Global colour/lighting first (analysis size, <= 640 px wide; the edit's neon pixels and what it
    does not show left out of the fit): "became greener" is then judged against the original's
    colours, so a green-tinted colour shift does not turn yellow or lime things into markers."""
    small = prep.small
    o_s, r_s = prep.rgb_small(), small(r.registered)
    hsv = cv2.cvtColor(r.registered, cv2.COLOR_RGB2HSV)
    neon_e = neon_mask(hsv, cfg)
    cov_s = cov_any = None
    if r.covered is not None:
        # not shown by the edit: neither "changed" nor "marker"; eroded for the edge's interpolation.
        # (On the fast path the intensity test keeps its border band; the flow test, whose patches
        # reach past it into replicated rows, uses this too.)
        cov_any = cv2.erode(small(r.covered.astype(np.uint8) * 255), np.ones((9, 9), np.uint8)) > 127
        cov_s = cov_any if r.reg.reframed else None
    excl = cv2.dilate(small(neon_e), np.ones((5, 5), np.uint8)) > 0
    colour_M = fit_colour(o_s, r_s, excl if cov_s is None else excl | ~cov_s)
    normalised = cv2.transform(r_s, colour_M)  # saturates to uint8
    return _Colours(o_s, r_s, neon_e, cov_any, cov_s, colour_M, normalised)


@dataclass
class _Marks:
    dots: list[dict]                     # plausible dots, best first (input px)
    big_green: list[dict]                # green regions too large for a dot
    gain: np.ndarray                     # how much greener each pixel became (int16)
    strong: np.ndarray                   # the marker mask (bool, closed)
    faint: np.ndarray                    # the faint marker mask (bool, closed)


def _find_dots(prep: PreparedInput, r: _Registered, c: _Colours, cfg: MarkerConfig) -> _Marks:
    h, w = prep.rgb.shape[:2]
    gain, strong, faint, beyond = green_change(prep, r.registered, c.colour_M, c.normalised if c.r_s is r.registered
                                               else None, c.neon_e, r.covered, cfg)
    strong, faint = close3(strong), close3(faint)
    dots, big_green = find_blobs(strong, gain, cfg, h * w, beyond)
    dots = drop_moved_green(dots, prep.rgb, c.neon_e > 0, cfg)
    dots = merge_close(dots, cfg.merge_radius_frac * float(np.hypot(w, h)))
    return _Marks(dots, big_green, gain, strong, faint)


def _changes(prep: PreparedInput, r: _Registered, c: _Colours, m: _Marks, flow_edit: np.ndarray,
             differs: np.ndarray | None, flow: Future | None, cfg: MarkerConfig,
             timings: dict[str, float]) -> tuple[np.ndarray, float, list[dict]]:
    """What changed outside the dot(s), judged at <= 640 px wide (coarse decisions): (the change
    mask, its share of what the edit shows, the changed regions in input px)."""
    h, w = prep.rgb.shape[:2]
    aw, ah = prep.analysis_size
    zone = dot_zone(m.dots, m.faint, prep, float(np.hypot(w, h)))
    border = border_px(prep, 0.0 if r.reg.reframed else warp_reach_px(r.reg.warp, w, h))
    changed = intensity_changed(prep, c.normalised, zone, border, c.cov_s, cfg)
    scfg = cfg if not r.reg.reframed else replace(cfg, structure_min=cfg.structure_min_reframed)
    moved = (structure_changed(prep, flow_edit, zone if c.cov_any is None else zone | ~c.cov_any, border, scfg,
                               cfg.region_min_frac * aw * ah, differs, flow, timings)
             if cfg.structure_check else np.zeros_like(changed))
    changed |= moved
    # share of what the edit shows (a crop that shows half the input must not halve the figure)
    changed_frac = float(changed.mean()) if c.cov_s is None else float(changed.sum() / max(1, c.cov_s.sum()))
    regions = regions_to_input_px(changed_regions(changed, moved, c.o_s, c.r_s, cfg, aw * ah), prep.analysis_scale)
    return changed, changed_frac, regions


def _evidence(prep: PreparedInput, edited: np.ndarray, r: _Registered, m: _Marks, changed_frac: float,
              regions: list[dict], margin: list[dict], cfg: MarkerConfig) -> Evidence:
    h, w = prep.rgb.shape[:2]
    area_total, diag = h * w, float(np.hypot(w, h))
    reg = r.reg
    best = m.dots[0] if m.dots else None

    def find_faint() -> list[dict]:
        # a faint mark must be dot-sized: 3-px specks of interpolation/JPEG ringing at an edge are not
        fdots, _ = find_blobs(m.faint, m.gain, cfg, area_total)
        fdots = [b for b in fdots if b["area_px"] >= cfg.faint_min_area_frac * area_total]
        return merge_close(fdots, cfg.merge_radius_frac * diag)
    cut = best is not None and r.covered is not None and near_uncovered(best, r.covered, cfg.out_of_view_margin_frac * diag)
    framing = (f" (the edit was re-framed: registered by {reg.kind}, residual {reg.residual:.3f}, "
               f"showing {reg.coverage:.0%} of the input)") if reg.reframed else ""
    return Evidence(m.dots, m.big_green, regions, changed_frac, margin,
                    margin_wins(margin, m.dots, edited, reg.warp, w, h, cfg), cut, framing, find_faint)


def detect_marker(original_rgb: np.ndarray | PreparedInput, edited_rgb: np.ndarray,
                  cfg: MarkerConfig = MarkerConfig()) -> MarkerDetection:
    """Locate the dot on the original's pixel grid and classify the edit (see the package doc). The
    original may be given prepared (`prepare_input`, e.g. while the model call was in flight)."""
    t0 = time.perf_counter()
    prep = original_rgb if isinstance(original_rgb, PreparedInput) else PreparedInput(original_rgb)
    edited = check_image(edited_rgb, "edited image")
    timings: dict[str, float] = {}

    r = _register(prep, edited, cfg)
    t1 = time.perf_counter()
    timings["register"] = (t1 - t0) * 1e3

    c = _fit_colours(prep, r, cfg)
    flow_edit = flow_input(c.normalised, c.cov_s, c.o_s)
    differs = differing(prep, flow_edit, cfg) if cfg.structure_check else None
    # the local-warp flow beside the marker masks when it will almost surely run; else in turn, if at all
    flow = (_side_thread().submit(local_warp_flow, prep.grey_small(), flow_edit, cfg.structure_preset)
            if flow_early(prep, differs, cfg) else None)
    m = _find_dots(prep, r, c, cfg)
    t2 = time.perf_counter()
    timings["threshold"] = (t2 - t1) * 1e3

    changed, changed_frac, regions = _changes(prep, r, c, m, flow_edit, differs, flow, cfg, timings)
    t3 = time.perf_counter()
    timings["change"] = (t3 - t2) * 1e3

    margin = r.margin.result() if r.margin is not None else []
    e = _evidence(prep, edited, r, m, changed_frac, regions, margin, cfg)
    status, pixel, message, blobs = verdict(e, cfg)
    det = MarkerDetection(status=status, pixel=pixel, message=message,
                          blobs=blobs if blobs is not None else [public_blob(b) for b in m.dots],
                          changed_frac=changed_frac, regions=regions, warp=r.reg.warp, registered=r.registered,
                          marker_mask=m.strong, change_mask=changed, timings_ms=timings, registration=r.reg,
                          covered_mask=r.covered, margin_blobs=margin)
    det.timings_ms["total"] = (time.perf_counter() - t0) * 1e3
    return det

