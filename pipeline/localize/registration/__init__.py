"""Map an editor's output onto the input's pixel grid without assuming how it was framed.

Fast path (what nearly every edit needs): resize per axis to the input size, then an affine ECC
registration for the few-pixel shift/zoom editors add. Its residual is 1 - ECC's correlation
coefficient (zero-mean, normalised, so a global lighting change does not raise it). When the fast
path does not converge, leaves a wild warp or a residual above `max_fast_residual`, the edit was
re-framed (centre-cropped to a square, padded/letterboxed, re-framed to 3:2 or 16:9, zoomed,
slightly rotated): keypoints matched between the input and the raw edited image give a RANSAC
similarity (crop, pad, zoom and rotation are all similarities: editors keep square pixels),
refined by an affine fitted to the motion of the input's corners (Lucas-Kanade). Which one was
used, its residual and how much of the input the edit covers are reported (`Registration`).

One module per mechanism:
  register.py    register_edit: which path, in which order (coarse look, precheck, fast, re-framed)
  resize_ecc.py  the fast path: ECC on the per-axis resized edit; the coarse look; grey residual
  reframed.py    the re-framed path: keypoint estimates, their refinement chain, the pick
  keypoints.py   keypoints + RANSAC similarity; the feature backends (`FEATURES`)
  corners.py     Lucas-Kanade on the input's corners (the default refinement)
  flow.py        the one DIS flow factory (`dis_flow`); the dense-flow refinement
  affine_fit.py  the robust affine fit both refinements use
  edges.py       gradient correlation: the judge between candidates
  warps.py       warp scaling, plausibility, coverage, the edit resampled onto the input grid
  grey.py        grey copies made once per size, fast area-filter shrinking
  prepare.py     the input's share, made before the edit arrives
  config.py, result.py  RegistrationConfig, Registration

Convention: `warp` (2x3) maps input-grid pixels x to pixels of the edited image resized per axis
to the input size (the "resized grid"), as `registered(x) = resized(warp @ [x, 1])`.
"""
from .config import RegistrationConfig
from .corners import lk_refine
from .edges import edge_residual
from .flow import dis_flow, flow_refine, refinement_flow
from .grey import Grey, map_to_input_grid, shrink
from .keypoints import FEATURES, feature_similarity
from .prepare import prepare_grey
from .register import register_edit
from .resize_ecc import coarse_ncc, ecc_affine, ecc_refine_raw, register_affine
from .result import Registration
from .warps import APPLY_REST, apply_warp, coverage_mask

__all__ = ["APPLY_REST", "FEATURES", "Grey", "Registration", "RegistrationConfig", "apply_warp", "coarse_ncc",
           "coverage_mask", "dis_flow", "ecc_affine", "ecc_refine_raw", "edge_residual", "feature_similarity",
           "flow_refine", "lk_refine", "map_to_input_grid", "prepare_grey", "refinement_flow", "register_affine",
           "register_edit", "shrink"]
