"""Dot candidates from the marker mask: connected components of a dot's size and shape
(`find_blobs`), minus green objects of the original that the edit moved (`drop_moved_green`),
merged when close (`merge_close`)."""
from __future__ import annotations

import cv2
import numpy as np

from .config import MarkerConfig
from .masks import neon_mask


def find_blobs(mask: np.ndarray, gain: np.ndarray, cfg: MarkerConfig, area_total: int,
               beyond: np.ndarray | None = None) -> tuple[list[dict], list[dict]]:
    """Plausible dots and too-large green regions among the mask's components. With `beyond` (0/1),
    a dot needs at least cfg.min_beyond_px of its pixels there (its pixels all count for its centre)."""
    mask = mask.astype(np.uint8)
    # components within the mask's bounding box only (the mask is usually a dot or two: labelling
    # the whole 1280x720 frame was 4 ms); labels, stats and centroids are shifted back
    bx, by, bw_, bh_ = cv2.boundingRect(mask)
    dots, big = [], []
    if bw_ == 0 or bh_ == 0:
        return dots, big
    n, labels, stats, cents = cv2.connectedComponentsWithStats(mask[by:by + bh_, bx:bx + bw_], connectivity=8)
    if n <= 1:
        return dots, big
    stats = stats.copy()
    stats[:, 0] += bx
    stats[:, 1] += by
    cents = cents + np.array([bx, by], float)
    gain = gain[by:by + bh_, bx:bx + bw_]
    fg = labels > 0  # sum over the few labelled pixels, not the whole image
    gain_sum = np.bincount(labels[fg], weights=gain[fg].astype(np.float64), minlength=n)
    n_beyond = (None if beyond is None else
                np.bincount(labels[fg], weights=beyond[by:by + bh_, bx:bx + bw_][fg].astype(np.float64), minlength=n))
    min_area = max(3, cfg.min_dot_area_frac * area_total)
    max_area = cfg.max_dot_area_frac * area_total
    for i in range(1, n):
        x, y, bw, bh, area = (int(v) for v in stats[i])
        if area < min_area:
            continue
        blob = {"pixel": [float(cents[i][0]), float(cents[i][1])], "area_px": area,
                "bbox": [x, y, bw, bh], "label": i}
        if area > max_area:
            big.append(blob)
            continue
        fill = area / float(bw * bh)
        elong = max(bw, bh) / max(1, min(bw, bh))
        if fill < cfg.min_fill or elong > cfg.max_elongation:
            continue
        if n_beyond is not None and n_beyond[i] < cfg.min_beyond_px:
            continue   # greener than the original only where resampling blended its own greens
        blob["score"] = float(area * max(1.0, gain_sum[i] / area))
        dots.append(blob)
    return dots, big


def drop_moved_green(dots: list[dict], original: np.ndarray, neon_edited: np.ndarray,
                     cfg: MarkerConfig) -> list[dict]:
    """Drop candidates that are a green object of the original moved or reshaped by the edit (a
    warp): next to them the original's green was lost. A dot adds green and removes none; the
    change test still sees the moved object."""
    if not dots:
        return dots
    # looked at around each candidate only (the original's HSV over the whole frame was ~2 ms at
    # 1280x720); the window is 2 px larger than the counted box, as far as the opening reaches
    H, W = original.shape[:2]
    k3 = np.ones((3, 3), np.uint8)
    keep = []
    for b in dots:
        x, y, bw, bh = b["bbox"]
        m = max(bw, bh)
        x0, y0, x1, y1 = max(0, x - m), max(0, y - m), min(W, x + bw + m), min(H, y + bh + m)
        X0, Y0, X1, Y1 = max(0, x0 - 2), max(0, y0 - 2), min(W, x1 + 2), min(H, y1 + 2)
        green_o = neon_mask(cv2.cvtColor(original[Y0:Y1, X0:X1], cv2.COLOR_RGB2HSV), cfg) > 0
        lost = green_o & ~neon_edited[Y0:Y1, X0:X1]
        n_lost = 0
        if lost.any():
            lost = cv2.morphologyEx(lost.astype(np.uint8), cv2.MORPH_OPEN, k3)  # not edge noise
            n_lost = int(np.count_nonzero(lost[y0 - Y0:y1 - Y0, x0 - X0:x1 - X0]))
        if n_lost < cfg.moved_green_frac * b["area_px"]:
            keep.append(b)
    return keep


def merge_close(dots: list[dict], radius_px: float) -> list[dict]:
    """Dots closer than `radius_px` as one (area-weighted centre, summed area and score), best first."""
    dots = sorted(dots, key=lambda b: -b["score"])
    merged: list[dict] = []
    for b in dots:
        for m in merged:
            if np.hypot(b["pixel"][0] - m["pixel"][0], b["pixel"][1] - m["pixel"][1]) < radius_px:
                tot = m["area_px"] + b["area_px"]
                m["pixel"] = [(m["pixel"][k] * m["area_px"] + b["pixel"][k] * b["area_px"]) / tot for k in (0, 1)]
                m["area_px"] = tot
                m["score"] += b["score"]
                break
        else:
            merged.append(dict(b))
    return sorted(merged, key=lambda b: -b["score"])
