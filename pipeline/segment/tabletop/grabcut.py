"""Image-level refinement: GrabCut on a crop around the geometric cluster, seeded by it."""
from __future__ import annotations

import cv2
import numpy as np

from .config import TabletopConfig


def _box_mask(H: int, W: int, box, margin: int) -> np.ndarray:
    m = np.zeros((H, W), bool)
    x0, y0, x1, y1 = box
    m[max(0, y0 - margin):min(H, y1 + margin), max(0, x0 - margin):min(W, x1 + margin)] = True
    return m


def _fill(mask: np.ndarray, close_px: int = 2) -> np.ndarray:
    """Close small gaps (depth cuts, holes) and fill the interior of the outer contour(s)."""
    m = mask.astype(np.uint8)
    if close_px > 0:
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * close_px + 1,) * 2)
        m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, k)
    contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    out = np.zeros_like(m)
    cv2.drawContours(out, contours, -1, 1, -1)
    return out > 0


def _refine(color, geo, valid, others, below, box, cfg: TabletopConfig) -> np.ndarray:
    """GrabCut seeded by the geometric mask, all on a crop around it (the frame's other pixels are
    never touched: at 1280x720 whole-frame morphology cost more than GrabCut itself)."""
    H, W = geo.shape
    vv, uu = np.nonzero(geo)
    size = max(uu.max() - uu.min(), vv.max() - vv.min()) + 1
    pad = int(max(12, 0.25 * size))
    x0, x1 = max(0, uu.min() - pad), min(W, uu.max() + pad + 1)
    y0, y1 = max(0, vv.min() - pad), min(H, vv.max() + pad + 1)
    g_c, oth_c = geo[y0:y1, x0:x1], others[y0:y1, x0:x1]
    filled = _fill(g_c)
    full = np.zeros((H, W), bool)

    def paste(m):
        full[y0:y1, x0:x1] = m
        return full

    scale = min(1.0, cfg.grabcut_max_side / max(x1 - x0, y1 - y0))
    cw, ch = max(8, int(round((x1 - x0) * scale))), max(8, int(round((y1 - y0) * scale)))

    def small(c, interp=cv2.INTER_NEAREST):
        if c.dtype == bool:
            c = c.astype(np.uint8)
        return cv2.resize(c, (cw, ch), interpolation=interp) if scale < 1 else c

    img = small(color[y0:y1, x0:x1], cv2.INTER_AREA)
    f = small(filled) > 0
    r = max(2, int(round(0.06 * size * scale)))   # rim width on the crop's grid
    ker = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1,) * 2)
    sure_fg = cv2.erode(f.astype(np.uint8), ker) > 0
    near = cv2.dilate(f.astype(np.uint8), ker) > 0
    gc = np.full(f.shape, cv2.GC_BGD, np.uint8)
    gc[near] = cv2.GC_PR_BGD
    gc[f] = cv2.GC_PR_FGD
    gc[sure_fg] = cv2.GC_FGD
    gc[(small(oth_c) > 0) & ~sure_fg] = cv2.GC_BGD
    gc[(small(below[y0:y1, x0:x1]) > 0) & ~sure_fg] = cv2.GC_BGD
    if box is not None:
        gc[~(small(_box_mask(H, W, box, 2)[y0:y1, x0:x1]) > 0)] = cv2.GC_BGD
    if not (gc == cv2.GC_FGD).any() or (gc == cv2.GC_BGD).sum() < 20:
        return paste(filled)
    bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
    cv2.setRNGSeed(cfg.seed)
    try:
        cv2.grabCut(np.ascontiguousarray(img[..., ::-1]), gc, None, bgd, fgd, cfg.grabcut_iters, cv2.GC_INIT_WITH_MASK)
    except cv2.error:
        return paste(filled)
    fg = ((gc == cv2.GC_FGD) | (gc == cv2.GC_PR_FGD)).astype(np.uint8)
    if scale < 1:
        # upsample the soft edge, not the blocky one
        fg = cv2.resize(fg.astype(np.float32), (x1 - x0, y1 - y0), interpolation=cv2.INTER_LINEAR) > 0.5
    out = (fg > 0) & ~oth_c
    # keep the connected part(s) that overlap the geometric cluster, filled
    n, lab = cv2.connectedComponents(out.astype(np.uint8), connectivity=8)
    if n > 2:
        hit = np.unique(lab[g_c & out])
        out = np.isin(lab, hit[hit > 0])
    return paste(_fill(out, close_px=1))
