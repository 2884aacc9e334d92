"""Warps between the input grid and the edit: how a 2x3 warp scales with the copy it was found
on, whether it is the few-percent warp the fast path allows, which input pixels the edit shows
(coverage), and the edit resampled onto the input grid (`apply_warp`)."""
from __future__ import annotations

import cv2
import numpy as np

from .grey import shrink


def scale_warp(warp: np.ndarray, sx: float, sy: float) -> np.ndarray:
    """A warp on a copy scaled by (sx, sy) -> the same warp at full size (and back with 1/s)."""
    w = warp.astype(np.float64).copy()
    w[0, 2] /= sx
    w[1, 2] /= sy
    w[0, 1] *= sy / sx
    w[1, 0] *= sx / sy
    return w


def plausible_small(warp: np.ndarray, w: int, h: int) -> bool:
    # Editors shift/zoom by a few percent at most on the fast path; a wild warp means ECC locked onto nonsense.
    A = warp[:, :2]
    return not (np.abs(A - np.eye(2)).max() > 0.15 or abs(warp[0, 2]) > 0.1 * w or abs(warp[1, 2]) > 0.1 * h)


def coverage_mask(warp: np.ndarray | None, w: int, h: int, size: tuple[int, int] | None = None) -> np.ndarray:
    """bool mask (at `size`, default (w, h)) of input pixels whose warped position lies on the edit."""
    size = size or (w, h)
    if warp is None:
        return np.ones((size[1], size[0]), bool)
    sx, sy = size[0] / w, size[1] / h
    ws = scale_warp(warp, 1 / sx, 1 / sy)
    ones = np.full((size[1], size[0]), 255, np.uint8)
    return cv2.warpAffine(ones, ws, size, flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=0) > 0


def coverage_frac(warp: np.ndarray | None, w: int, h: int) -> float:
    """Share of the input grid the edit shows under `warp` (judged on a 64-px-wide mask)."""
    return float(coverage_mask(warp, w, h, (64, max(2, int(round(64 * h / w))))).mean()) if warp is not None else 1.0


def corner_shift_px(a: np.ndarray, b: np.ndarray, w: int, h: int) -> float:
    """How far two warps of a w x h image disagree at its corners (px of their target)."""
    c = np.array([[0, 0, 1], [w, 0, 1], [0, h, 1], [w, h, 1]], float)
    return float(np.abs(c @ a.T - c @ b.T).max())


APPLY_REST = cv2.INTER_LINEAR   # how apply_warp shrinks a magnified edit by the part of c below a whole factor


def apply_warp(resized: np.ndarray | None, warp: np.ndarray | None, reframed: bool = False,
               edited: np.ndarray | None = None, size: tuple[int, int] | None = None) -> np.ndarray:
    """The edit on the input grid. Fast path: the per-axis resized edit warped by `warp`, edge pixels
    replicated into the few-px band it leaves. Re-framing (`edited` given): straight from the raw
    edit - going through the per-axis resize would squash a square crop of a 16:9 input to 56 % of
    its rows and blur every edge - black where the edit shows no input (masked out of every test);
    `resized` may then be None, with the input's `size` (w, h) given."""
    if warp is None:
        return resized
    w, h = size if size is not None else resized.shape[1::-1]
    if not reframed or edited is None:
        return cv2.warpAffine(resized, warp, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                              borderMode=cv2.BORDER_REPLICATE)
    he, we = edited.shape[:2]
    A = np.diag([we / w, he / h]) @ warp            # input grid -> raw edit pixels
    c = float(np.sqrt(abs(np.linalg.det(A[:, :2]))))
    src = edited
    if c > 1.25:  # the edit shows the input magnified: shrink it uniformly first (no aliasing)
        k = int(c)
        if k >= 2 and c / k <= 1.25:   # by a whole factor (fast area filter); the warp takes the rest
            src = cv2.resize(edited, (we // k, he // k), interpolation=cv2.INTER_AREA)
        else:
            src = shrink(edited, (max(16, int(round(we / c))), max(16, int(round(he / c)))), APPLY_REST)
        A = np.diag([src.shape[1] / we, src.shape[0] / he]) @ A
    return cv2.warpAffine(src, A, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0))
