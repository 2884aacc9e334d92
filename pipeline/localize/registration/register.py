"""`register_edit`: which path registers an edit. The fast path (resize_ecc.py) when the per-axis
resize lines the edit up; the re-framed path (reframed.py) when it does not - told by a 64-px
coarse look, then, for a look between min_coarse_ncc and precheck_below_ncc, by a 160-px ECC
precheck (or, when the edit's aspect ratio is not the input's, by the keypoints first)."""
from __future__ import annotations

import time

import numpy as np

from .config import RegistrationConfig
from .grey import Grey, map_to_input_grid
from .reframed import KeypointEstimates, keypoint_estimates, register_reframed
from .resize_ecc import coarse_ncc, ecc_affine
from .result import Registration
from .warps import coverage_frac, plausible_small


class _Edit:
    """One register_edit call: the two images, their grey copies (each smaller copy made once),
    the coarse look, and the raw edit's grey and keypoints, made only when asked for."""

    def __init__(self, original, edited: np.ndarray, cfg: RegistrationConfig, kind0: str, t0: float):
        self.edited, self.cfg, self.kind0, self.t0 = edited, cfg, kind0, t0
        self.h, self.w = original.shape[:2]
        self.he, self.we = edited.shape[:2]
        self._edit_grey: Grey | None = None
        self._estimates: KeypointEstimates | None = None
        w, h, we, he = self.w, self.h, self.we, self.he
        self.aspect_changed = abs(np.log((we / he) / (w / h))) > cfg.keypoints_first_aspect
        if self.aspect_changed and cfg.features:
            # likely a re-framing, which needs the raw edit's grey and never the resized colour image: the
            # resized grid's grey from the raw grey (the colour resize, ~1.5 ms at 1280x720, only if the
            # fast path wins)
            self.resized, self.gr = None, Grey(map_to_input_grid(self.edit_grey().full, w, h))
        else:
            self.resized = map_to_input_grid(edited, w, h)
            self.gr = Grey(self.resized)
        self.go = original if isinstance(original, Grey) else Grey(original)
        # A re-framed edit leaves ECC iterating to its limit without converging: a coarse look first
        self.coarse = coarse_ncc(self.go, self.gr) if cfg.features else 1.0

    def edit_grey(self) -> Grey:
        if self._edit_grey is None:
            self._edit_grey = Grey(self.edited)
        return self._edit_grey

    def keypoints(self) -> KeypointEstimates:
        if self._estimates is None:
            self._estimates = keypoint_estimates(self.go, self.edit_grey(), self.cfg)
        return self._estimates

    def done(self, r: Registration) -> tuple[np.ndarray | None, Registration]:
        if r.warp is None:
            r.kind = self.kind0
        r.coverage = coverage_frac(r.warp, self.w, self.h)
        out = self.resized if self.resized is not None or r.reframed else map_to_input_grid(self.edited, self.w, self.h)
        r.ms = (time.perf_counter() - self.t0) * 1e3
        return out, r


def _precheck(job: _Edit) -> tuple[bool, bool, np.ndarray | None]:
    """(a re-framing: skip the full ECC, told by the keypoints rather than the ECC precheck, the
    precheck's warp). Only for a coarse look in the uncertain range: clean edits read above it."""
    cfg, w, h = job.cfg, job.w, job.h
    pre_failed, pre_skipped, wp = False, False, None
    uncertain = cfg.min_coarse_ncc <= job.coarse < cfg.precheck_below_ncc and bool(cfg.features)
    if uncertain and job.aspect_changed:
        # the edit's aspect ratio is not the input's and the per-axis resize does not line it up:
        # a crop, pad or re-framing, or a squashed zoom. The keypoints (needed for the first three
        # anyway) tell which: a similarity that is no small warp of the resized grid skips the ECC
        # precheck (~4 ms); anything else goes on as below.
        M = job.keypoints()[0]
        if M is not None and not plausible_small(np.diag([w / job.we, h / job.he]) @ M, w, h):
            pre_failed = pre_skipped = True
    if (not pre_failed and uncertain and cfg.precheck_px and cfg.precheck_px < min(cfg.max_px, w)):
        wp, _ = ecc_affine(job.go, job.gr, None, cfg.precheck_px, iterations=cfg.precheck_iterations)
        pre_failed = wp is None or not plausible_small(wp, w, h)
    return pre_failed, pre_skipped, wp


def _fast_path(job: _Edit, init: np.ndarray | None = None) -> Registration:
    """The full ECC on the resized grid (from `init`), when the coarse look allows it."""
    cfg, kind0, coarse = job.cfg, job.kind0, job.coarse
    if coarse >= cfg.min_coarse_ncc:
        warp, cc = ecc_affine(job.go, job.gr, init, cfg.max_px)
    else:
        warp, cc = None, float("nan")
    ok = warp is not None and plausible_small(warp, job.w, job.h)
    return Registration(f"{kind0}+ecc", warp if ok else None, 1 - cc if ok else float("nan"),
                        tried=[f"{kind0}+ecc" if coarse >= cfg.min_coarse_ncc else f"{kind0}(coarse ncc {coarse:.2f})"])


def register_edit(original: np.ndarray, edited: np.ndarray, cfg: RegistrationConfig = RegistrationConfig()
                  ) -> tuple[np.ndarray | None, Registration]:
    """(edited image resized per axis to the input grid, Registration). Apply `Registration.warp`
    with `apply_warp` to get the edit on the input grid. The resized image may be None when the
    edit was re-framed (`Registration.reframed`; apply_warp then warps the raw edit)."""
    t0 = time.perf_counter()
    h, w = original.shape[:2]   # an image or its Grey copy (prepare_grey: made while the model call is in flight)
    he, we = edited.shape[:2]
    kind0 = "identity" if (he, we) == (h, w) else "resize"
    if not cfg.ecc:
        return map_to_input_grid(edited, w, h), Registration(kind0, None, float("nan"), ms=(time.perf_counter() - t0) * 1e3,
                                                             tried=[kind0])
    job = _Edit(original, edited, cfg, kind0, t0)
    pre_failed, pre_skipped, wp = _precheck(job)
    if pre_failed:  # a re-framing: the full ECC only if the keypoints find nothing either
        fast = Registration(f"{kind0}+ecc", None, float("nan"),
                            tried=[f"{kind0}(keypoints: re-framed)" if pre_skipped else f"{kind0}+ecc@{cfg.precheck_px}px"])
    else:
        # a zoom or rotation the precheck followed: the full ECC goes on from its warp (6-10 % zoom:
        # ~14 -> ~5 ms at 1280x720, the same warp to 1e-4 px), not from identity again
        fast = _fast_path(job, wp)
        if fast.warp is not None and fast.residual <= cfg.max_fast_residual or not cfg.features:
            return job.done(fast)
    # --- the edit was re-framed (or re-rendered): keypoints, then refinement from their estimate ---
    best, tried = register_reframed(job.go, job.edit_grey(), job.gr, job.keypoints(), fast, cfg)
    if best is fast and pre_failed:  # the keypoints found nothing: what the full ECC makes of it, as before
        fast = best = _fast_path(job)
        tried = tried + fast.tried
        if fast.warp is None:
            best.kind = kind0
    best.tried = tried
    return job.done(best)
