"""The registration's settings (`RegistrationConfig`): every threshold and size of every path, with
the measurement behind it where one was made (docs/registration.md)."""
from __future__ import annotations

from dataclasses import dataclass

import cv2


@dataclass(frozen=True)
class RegistrationConfig:
    ecc: bool = True
    max_px: int = 320                 # ECC works on copies at most this wide
    max_fast_residual: float = 0.12   # 1 - ECC cc above this: try the feature path (clean edits: < 0.05)
    features: str = "orb"             # key of FEATURES; "" disables the feature path
    feature_px: int = 480             # keypoints on copies at most this wide, this many (640 px / 2000: 2x the time)
    n_features: int = 1000
    retry_below_inliers: int = 25     # fewer inliers than this (or none): keypoints again at retry_px / retry_features
    retry_px: int = 640               # (a fit to few inliers at 480 px can be off by 10-30 px at the far corners);
    retry_features: int = 2000        # that estimate is kept unless it has fewer inliers
    ratio: float = 0.8                # Lowe's ratio test
    ransac_px: float = 3.0            # at the feature scale
    min_inliers: int = 12
    min_coverage: float = 0.25        # of the input: less than this shown by the edit is no registration
    better_by: float = 0.02           # the feature path must lower the residual by this much to win
    min_coarse_ncc: float = 0.7       # below this at 64 px wide the per-axis resize is far off: skip the fast ECC
    refine_iterations: int = 30       # ECC from the keypoint estimate (already within a pixel or two)
    flow_px: int = 640                # the refinement of the keypoint estimate works at this width
    # "lk": pyramidal Lucas-Kanade on corners of the input (goodFeaturesToTrack), an affine fitted to
    # their motion - corners have no aperture problem, and a pass costs ~2-4 ms; "dis": an affine fitted
    # to dense DIS flow (the earlier method: ~12 ms a pass at finest scale 1, and its affine fit sees the
    # aperture problem on flat-shaded scenes, hence flow_fit="both")
    refine: str = "lk"
    lk_corners: int = 1500            # corners of the input at flow_px: at most this many, quality level and
    lk_quality: float = 0.001         # spacing low enough that flat-shaded scenes (few strong corners) give
    lk_min_distance: int = 4          # a few hundred (600 / 0.005 / 6: 5 of 40 square crops > 1 px off)
    lk_win: int = 21                  # LK window (px at flow_px; 15: the 640x480 square crop was off by 0.5 px
    lk_levels: int = 2                # and refused) and pyramid levels: a keypoint fit is within a few px
    lk_min_points: int = 20           # fewer tracked corners than this (after trimming): no fit
    flow_passes: int = 2              # another pass only when the first moved the estimate by more than
    flow_again_px: float = 0.25       # this (px at the flow's scale, at the far corners): a poor keypoint fit
                                      # (lk: a third pass changed no pick on 100 tasks x crop/pad/3:2; dis needed
                                      # 3 - pad_square task 048 - so set flow_passes=3 with refine="dis")
    flow_preset: int = cv2.DISOPTICAL_FLOW_PRESET_FAST
    # DIS settings over the preset (None: the preset's): an affine is fitted to the flow, so the
    # variational smoothing is not needed, but the finest pyramid level matters (FAST's finest is 1/4
    # of the image: too coarse to place edges within a pixel)
    flow_finest_scale: int | None = 1
    flow_patch: int | None = None
    flow_stride: int | None = None
    flow_gd_iterations: int | None = None
    flow_vr_iterations: int | None = 0
    flow_fit: bool | str = "both"     # affine fitted to the whole flow (False), along the gradient (True), both
                                      # (each a candidate; the chain goes on from the one edges agree with best)
    edge_px: int = 480                # the gradient correlation that picks the refinement, at this width (320: too coarse)
    edge_erode: int = 11              # ...over what the warped edit shows less this band (px at edge_px): the blur and
                                      # Sobel ring at the edit's edge must be outside it (5: that ring decided the
                                      # pick; a keypoint fit 1.5 px off beat a flow fit 0.3 px off on square crops)
    precheck_px: int = 160            # ECC at this width first (20 iterations, ~2 ms): a re-framing that got past the
    precheck_iterations: int = 15     # coarse look leaves an implausible warp here, and the full ECC (up to 60
                                      # iterations at max_px, ~35 ms when it does not converge) is skipped; 0: off
    precheck_below_ncc: float = 0.95  # ...only when the coarse look is below this (clean edits read >= 0.97: as before)
    keypoints_first_aspect: float = 0.02  # |log| of the edit's aspect over the input's above this (and the coarse look
                                          # in the precheck's range): keypoints before the precheck, see register_edit
