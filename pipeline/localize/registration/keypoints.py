"""Keypoints matched between the input and the raw edit, and the RANSAC similarity they give: the
re-framed path's first estimate (crop, pad, zoom and rotation are similarities - editors keep
square pixels). Feature backends are a registry (`FEATURES`): ORB (the default, the fastest - the
measured comparison is in docs/registration.md) and SIFT. AKAZE is not in OpenCV 5's main
modules (it moved to opencv_contrib), so it is not offered."""
from __future__ import annotations

from typing import Callable

import cv2
import numpy as np

from .config import RegistrationConfig
from .grey import Grey, grey_small, scaled_size


def _orb(cfg: RegistrationConfig):
    # a lower FAST threshold than the default 20: flat-shaded indoor scenes have few strong corners
    return cv2.ORB_create(nfeatures=cfg.n_features, fastThreshold=7, scaleFactor=1.2, nlevels=8), cv2.NORM_HAMMING


def _sift(cfg: RegistrationConfig):
    return cv2.SIFT_create(nfeatures=cfg.n_features), cv2.NORM_L2


FEATURES: dict[str, Callable[[RegistrationConfig], tuple]] = {"orb": _orb, "sift": _sift}


def detect_keypoints(img, size: tuple[int, int], kind: str, cfg: RegistrationConfig) -> tuple[np.ndarray, np.ndarray | None]:
    """(keypoint positions N x 2 float32, descriptors) of the grey copy at `size`; kept in a `Grey`'s
    memo (the input's are then found once, before the edit arrives)."""
    key = ("keypoints", kind, size, cfg.n_features)
    memo = img.memo if isinstance(img, Grey) else {}
    if key not in memo:
        det, _ = FEATURES[kind](cfg)
        kp, desc = det.detectAndCompute(grey_small(img, size), None)
        memo[key] = (np.float32([k.pt for k in kp]).reshape(-1, 2), desc)
    return memo[key]


def feature_similarity(original: np.ndarray, edited: np.ndarray, cfg: RegistrationConfig = RegistrationConfig(),
                       kind: str | None = None) -> tuple[np.ndarray | None, int]:
    """RANSAC similarity M (2x3) mapping input pixels to raw edited-image pixels, and its inlier count."""
    kind = kind or cfg.features
    _, norm = FEATURES[kind](cfg)
    h, w = original.shape[:2]
    he, we = edited.shape[:2]       # images or Grey copies
    size_o, so = scaled_size(w, h, cfg.feature_px)
    # the edit at about the same pixel count as the input's copy: its content scale is then within
    # the pyramid's reach for the framings editors produce
    se = min(1.0, np.sqrt((w * so) * (h * so) / (we * he)))
    pa_all, da = detect_keypoints(original, size_o, kind, cfg)
    pb_all, db = detect_keypoints(edited, (max(16, int(round(we * se))), max(16, int(round(he * se)))), kind, cfg)
    if da is None or db is None or len(pa_all) < cfg.min_inliers or len(pb_all) < cfg.min_inliers:
        return None, 0
    matches = cv2.BFMatcher(norm).knnMatch(da, db, k=2)
    good = [m[0] for m in matches if len(m) == 2 and m[0].distance < cfg.ratio * m[1].distance]
    # one match per edit keypoint (the closest): many input keypoints on a repeated pattern matched
    # to one edit keypoint let RANSAC agree on a zero-scale "similarity"
    best_for: dict[int, cv2.DMatch] = {}
    for m in good:
        if m.trainIdx not in best_for or m.distance < best_for[m.trainIdx].distance:
            best_for[m.trainIdx] = m
    good = list(best_for.values())
    if len(good) < cfg.min_inliers:
        return None, 0
    pa = pa_all[[m.queryIdx for m in good]]
    pb = pb_all[[m.trainIdx for m in good]]
    M, inl = cv2.estimateAffinePartial2D(pa, pb, method=cv2.RANSAC, ransacReprojThreshold=cfg.ransac_px,
                                         maxIters=2000, confidence=0.995)
    n_in = int(inl.sum()) if inl is not None else 0
    if M is None or n_in < cfg.min_inliers or not (0.2 < np.sqrt(abs(np.linalg.det(M[:, :2]))) < 5.0):
        return None, n_in
    # back to full-size pixels: x_e = (M @ [x * so, 1]) / se
    M = M.astype(np.float64)
    M[:, :2] *= so / se
    M[:, 2] /= se
    return M, n_in
