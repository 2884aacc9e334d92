"""The fast path: the edit resized per axis onto the input grid, then an affine ECC for the
few-pixel shift/zoom editors add. Also the quick looks that decide whether it can work at all
(the 64-px coarse correlation) and the grey residual that compares a candidate with it."""
from __future__ import annotations

import cv2
import numpy as np

from .grey import coarse_size, grey_small
from .warps import plausible_small, scale_warp


def ecc_affine(original: np.ndarray, resized: np.ndarray, init: np.ndarray | None = None, max_px: int = 320,
               mask: np.ndarray | None = None, iterations: int = 60) -> tuple[np.ndarray | None, float]:
    """ECC affine warp W (2x3, full-size pixels) with resized(W x) ~ original(x), and its correlation
    coefficient (-1..1); (None, nan) if it does not converge."""
    h, w = original.shape[:2]
    s = min(1.0, max_px / w)
    size = (max(16, int(round(w * s))), max(16, int(round(h * s))))
    a = grey_small(original, size).astype(np.float32)
    b = grey_small(resized, size).astype(np.float32)
    sx, sy = size[0] / w, size[1] / h
    w0 = np.eye(2, 3, dtype=np.float32) if init is None else scale_warp(init, 1 / sx, 1 / sy).astype(np.float32)
    m = None if mask is None else cv2.resize(mask.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST)
    try:
        cc, warp = cv2.findTransformECC(a, b, w0, cv2.MOTION_AFFINE,
                                        (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, iterations, 1e-5), m, 3)
    except cv2.error:
        return None, float("nan")
    return scale_warp(warp, sx, sy), float(cc)


def ecc_refine_raw(original: np.ndarray, edited: np.ndarray, A: np.ndarray, max_px: int = 320,
                   iterations: int = 30) -> tuple[np.ndarray | None, float]:
    """ECC affine refinement of A (input px -> raw edit px) against the raw edit, each side at about
    the same content scale (the per-axis resized grid would squash a re-framed edit's rows)."""
    h, w = original.shape[:2]
    he, we = edited.shape[:2]
    so = min(1.0, max_px / w)
    c = float(np.sqrt(abs(np.linalg.det(A[:, :2]))))        # edit px per input px
    se = min(1.0, so / max(c, 1e-6))
    a = grey_small(original, (max(16, int(round(w * so))), max(16, int(round(h * so))))).astype(np.float32)
    b = grey_small(edited, (max(16, int(round(we * se))), max(16, int(round(he * se))))).astype(np.float32)
    Ss = np.diag([b.shape[1] / we, b.shape[0] / he])
    Wsmall = Ss @ A @ np.diag([w / a.shape[1], h / a.shape[0], 1.0])
    try:
        cc, Wr = cv2.findTransformECC(a, b, Wsmall.astype(np.float32), cv2.MOTION_AFFINE,
                                      (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, iterations, 1e-5), None, 3)
    except cv2.error:
        return None, float("nan")
    Af = np.linalg.inv(Ss) @ Wr.astype(np.float64) @ np.diag([a.shape[1] / w, a.shape[0] / h, 1.0])
    return Af, float(cc)


def register_affine(original: np.ndarray, edited: np.ndarray, max_px: int = 320) -> np.ndarray | None:
    """The fast path's ECC from identity, with its sanity bound (kept for callers of the old API)."""
    warp, _ = ecc_affine(original, edited, None, max_px)
    return warp if warp is not None and plausible_small(warp, *original.shape[1::-1]) else None


def coarse_ncc(a: np.ndarray, b: np.ndarray, warp: np.ndarray | None = None, width: int = 64) -> float:
    """Normalised correlation of blurred 64-px-wide grey copies (under `warp`): a 1-2 ms look at
    whether two framings agree at all (a few-% shift/zoom is about a pixel here)."""
    h, w = a.shape[:2]
    size = coarse_size(w, h, width)
    x = cv2.GaussianBlur(grey_small(a, size).astype(np.float32), (0, 0), 1.0)
    y = grey_small(b, size).astype(np.float32)
    m = np.ones(size[::-1], bool)
    if warp is not None:
        ws = scale_warp(warp, w / size[0], h / size[1])
        y = cv2.warpAffine(y, ws, size, flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderValue=-1)
        m = y >= 0
    y = cv2.GaussianBlur(y, (0, 0), 1.0)
    x, y = x[m] - x[m].mean(), y[m] - y[m].mean()
    return float((x * y).sum() / max(1e-9, np.sqrt((x * x).sum() * (y * y).sum())))


def grey_residual(original: np.ndarray, resized: np.ndarray, warp: np.ndarray, max_px: int) -> float:
    """1 - normalised correlation of the grey images under `warp`, over the covered part."""
    h, w = original.shape[:2]
    s = min(1.0, max_px / w)
    size = (max(16, int(round(w * s))), max(16, int(round(h * s))))
    a = grey_small(original, size).astype(np.float32)
    b = grey_small(resized, size).astype(np.float32)
    ws = scale_warp(warp, 1 / (size[0] / w), 1 / (size[1] / h))
    bw = cv2.warpAffine(b, ws, size, flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderValue=np.nan)
    m = np.isfinite(bw)
    if m.sum() < 100:
        return float("nan")
    x, y = a[m] - a[m].mean(), bw[m] - bw[m].mean()
    return float(1 - (x * y).sum() / max(1e-9, np.sqrt((x * x).sum() * (y * y).sum())))
