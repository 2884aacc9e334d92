"""The re-framed path's refinement by default (`refine="lk"`): the input's corners tracked by
pyramidal Lucas-Kanade into the edit warped by the keypoint estimate, and an affine fitted to
their motion. Corners have no aperture problem, which the dense-flow fit (flow.py) has on
flat-shaded scenes, and a pass costs ~2-4 ms."""
from __future__ import annotations

import cv2
import numpy as np

from .affine_fit import robust_affine
from .config import RegistrationConfig
from .grey import Grey, edit_source, scaled_size


def input_corners(go: Grey, size: tuple[int, int], cfg: RegistrationConfig) -> np.ndarray | None:
    """Corners of the input's grey copy at `size` (N x 1 x 2 float32), found once per image."""
    key = ("corners", size, cfg.lk_corners, cfg.lk_quality, cfg.lk_min_distance)
    if key not in go.memo:
        go.memo[key] = cv2.goodFeaturesToTrack(go.at(size), cfg.lk_corners, cfg.lk_quality, cfg.lk_min_distance,
                                               blockSize=5)
    return go.memo[key]


def lk_refine(original, edited, A: np.ndarray, cfg: RegistrationConfig = RegistrationConfig()) -> list:
    """Refine A (input px -> raw edit px) by an affine fitted (robustly, as flow_refine's) to the
    motion of the input's corners between the input and the edit warped by A, tracked by pyramidal
    Lucas-Kanade at <= cfg.flow_px. [the refined A] or [None]. Images or `Grey` copies.

    LK assumes equal brightness: the warped edit's grey is first matched to the input's by mean and
    spread over what it shows (editors shift colours globally)."""
    go = original if isinstance(original, Grey) else Grey(original)
    ge = edited if isinstance(edited, Grey) else Grey(edited)
    h, w = go.shape
    size, s = scaled_size(w, h, cfg.flow_px)
    a = go.at(size)
    src, Ws = edit_source(ge, A @ np.diag([1 / s, 1 / s, 1.0]))
    b = cv2.warpAffine(src, Ws, size, flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderValue=0)
    valid = cv2.warpAffine(np.full(src.shape, 255, np.uint8), Ws, size, flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
                           borderValue=0)
    keep = cv2.erode(valid, np.ones((17, 17), np.uint8))       # corners whose window lies on the edit
    p0 = input_corners(go, size, cfg)
    if p0 is None:
        return [None]
    p0 = p0[keep[p0[:, 0, 1].astype(int), p0[:, 0, 0].astype(int)] > 0]
    if len(p0) < cfg.lk_min_points:
        return [None]
    (ma,), (sa,) = (v.ravel() for v in cv2.meanStdDev(a, mask=keep))
    (mb,), (sb,) = (v.ravel() for v in cv2.meanStdDev(b, mask=keep))
    gain = float(sa / max(sb, 1e-6))
    bn = cv2.addWeighted(b, gain, b, 0.0, float(ma - mb * gain))     # saturates to 0..255
    p1, st, _ = cv2.calcOpticalFlowPyrLK(a, bn, p0, None, winSize=(cfg.lk_win, cfg.lk_win), maxLevel=cfg.lk_levels,
                                         criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01))
    ok = st[:, 0] > 0
    if ok.sum() < cfg.lk_min_points:
        return [None]
    xs, ys = p0[ok, 0, 0].astype(np.float64), p0[ok, 0, 1].astype(np.float64)
    fx, fy = p1[ok, 0, 0] - xs, p1[ok, 0, 1] - ys
    D3 = robust_affine(xs, ys, fx, fy, None, None, None, size, along_gradient=False, min_n=cfg.lk_min_points)
    if D3 is None:
        return [None]
    A_src = (np.vstack([Ws, [0, 0, 1]]) @ D3 @ np.diag([s, s, 1.0]))[:2]    # full input px -> (shrunk) edit px
    return [np.diag([ge.shape[1] / src.shape[1], ge.shape[0] / src.shape[0]]) @ A_src]
