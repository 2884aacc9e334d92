"""The re-framed path: the edit was cropped, padded, re-framed, zoomed or rotated, so the per-axis
resize does not line it up. Keypoint similarities are the starting estimates; each is refined by
an affine fitted to the motion left after it (Lucas-Kanade on the input's corners, or dense flow),
and the candidate under which edges agree best is kept - a pass can diverge from a poor keypoint
fit on flat-shaded scenes. (ECC from the keypoint estimate drifted by ~1 % in scale there.)"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from .config import RegistrationConfig
from .corners import lk_refine
from .edges import edge_residual
from .flow import flow_refine, refinement_flow
from .grey import Grey
from .keypoints import feature_similarity
from .resize_ecc import grey_residual
from .result import Registration
from .warps import corner_shift_px, coverage_frac

# (best similarity input px -> raw edit px, its inliers, every estimate, what was tried)
KeypointEstimates = tuple[np.ndarray | None, int, list[np.ndarray], list[str]]


def keypoint_estimates(go: Grey, ge: Grey, cfg: RegistrationConfig) -> KeypointEstimates:
    """The keypoint similarities between the input `go` and the raw edit `ge`. With few inliers the
    keypoints run again at a finer scale; both estimates are refined and the best refinement kept
    (more inliers is not always the better fit)."""
    M, n_in = feature_similarity(go, ge, cfg)
    tried, starts = [cfg.features], [] if M is None else [M]
    if (M is None or n_in < cfg.retry_below_inliers) and cfg.retry_px:
        M2, n2 = feature_similarity(go, ge, replace(cfg, feature_px=cfg.retry_px, n_features=cfg.retry_features))
        tried.append(f"{cfg.features}@{cfg.retry_px}px")
        if M2 is not None:
            starts.append(M2)
            if M is None or n2 > n_in:
                M, n_in = M2, n2
    return M, n_in, starts, tried


class _EdgeScore:
    """edge_residual of a candidate (input px -> raw edit px), computed once per candidate array:
    the chain's pick and the final pick judge the same arrays."""

    def __init__(self, go: Grey, ge: Grey, cfg: RegistrationConfig):
        self.go, self.ge, self.cfg = go, ge, cfg
        self._by_id: dict[int, tuple[np.ndarray, float]] = {}   # holding the array: no id reuse

    def __call__(self, A: np.ndarray) -> float:
        if id(A) not in self._by_id:
            self._by_id[id(A)] = (A, edge_residual(self.go, self.ge, A, self.cfg.edge_px, erode=self.cfg.edge_erode))
        return self._by_id[id(A)][1]


def _refinement_chain(go: Grey, ge: Grey, M0: np.ndarray, score: _EdgeScore,
                      cfg: RegistrationConfig) -> list[tuple[str, np.ndarray]]:
    """The refinements of one keypoint estimate M0, pass after pass (another only when one moved
    the estimate by more than cfg.flow_again_px at the flow's scale), as (kind, A) candidates. A fit
    that moved the corners by more than 4 % of the width is lost (tens of px) and ends the chain;
    one beyond 2 % goes on the chain but is no candidate."""
    h, w = go.shape
    he, we = ge.shape
    s_flow = min(1.0, cfg.flow_px / w)
    out = []
    Ar = M0
    for _ in range(cfg.flow_passes):
        fits = (lk_refine(go, ge, Ar, cfg) if cfg.refine == "lk" else
                flow_refine(go, ge, Ar, cfg.flow_px, flow=refinement_flow(cfg), normal=cfg.flow_fit))
        fits = [f for f in (fits if isinstance(fits, list) else [fits]) if f is not None
                and corner_shift_px(f, M0, we, he) * w / we < 0.04 * w]
        if not fits:
            break
        for f in fits:
            if corner_shift_px(f, M0, we, he) * w / we < 0.02 * w:
                out.append((f"{cfg.features}+flow", f))
        nxt = min(fits, key=score) if len(fits) > 1 else fits[0]
        moved = corner_shift_px(np.linalg.solve(np.vstack([nxt, [0, 0, 1]]), np.vstack([Ar, [0, 0, 1]]))[:2],
                                np.eye(2, 3), w, h) * s_flow
        Ar = nxt
        if moved <= cfg.flow_again_px:
            break
    return out


def best_refinement(go: Grey, ge: Grey, starts: list[np.ndarray], cfg: RegistrationConfig) -> tuple[str, np.ndarray]:
    """(kind, A input px -> raw edit px): of every keypoint estimate and each refinement pass, the
    one with the best gradient correlation."""
    score = _EdgeScore(go, ge, cfg)
    cands: list[tuple[str, np.ndarray]] = []
    for M0 in starts:
        cands.append((cfg.features, M0))
        cands += _refinement_chain(go, ge, M0, score, cfg)
    if len(cands) > 1:
        return min(cands, key=lambda c: score(c[1]))
    return cands[0]


def register_reframed(go: Grey, ge: Grey, gr: Grey, estimates: KeypointEstimates, fast: Registration,
                      cfg: RegistrationConfig) -> tuple[Registration, list[str]]:
    """(the better of the fast path's `fast` and the refined keypoint registration, what was tried).
    `gr`: the edit resized per axis to the input grid, where the two are compared by grey residual;
    the keypoint registration must lower it by cfg.better_by to win."""
    h, w = go.shape
    he, we = ge.shape
    best = fast
    M, n_in, starts, tried_kp = estimates
    tried = fast.tried + tried_kp
    if M is not None and coverage_frac(np.diag([w / we, h / he]) @ M, w, h) >= cfg.min_coverage:
        kind, A_best = best_refinement(go, ge, starts, cfg)
        cand = Registration(kind, np.diag([w / we, h / he]) @ A_best, float("nan"), n_inliers=n_in)
        cand.residual = grey_residual(go, gr, cand.warp, cfg.max_px)
        if not np.isfinite(best.residual) or cand.residual < best.residual - cfg.better_by:
            best = cand
            best.fast_residual = fast.residual
    return best, tried
