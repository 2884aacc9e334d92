"""The intensity change test: what changed outside the dot(s) beyond the original's local range;
and the changed regions, each judged a new object (colours the scene does not have nearby) or an
alteration."""
from __future__ import annotations

import cv2
import numpy as np

from .colour import max_channel
from .config import MarkerConfig
from .prepared import PreparedInput


def dot_zone(dots: list[dict], faint: np.ndarray, prep: PreparedInput, diag: float) -> np.ndarray:
    """The intended change at the analysis size (bool): each dot and a margin for its halo and JPEG
    ringing, and the faint mask's pixels next to them."""
    s = prep.analysis_scale
    aw, ah = prep.analysis_size
    faint_s = prep.small(faint.astype(np.uint8)) > 0
    zone = np.zeros((ah, aw), np.uint8)
    for b in dots:
        r = int((np.sqrt(b["area_px"] / np.pi) * 2.5 + 0.006 * diag) * s)
        cv2.circle(zone, (int(round(b["pixel"][0] * s)), int(round(b["pixel"][1] * s))), r, 1, -1)
    zone = zone > 0
    zone |= faint_s & (cv2.dilate(zone.astype(np.uint8), np.ones((9, 9), np.uint8)) > 0)
    return zone


def border_px(prep: PreparedInput, reach_px: float) -> int:
    """The band along the border (analysis px) where a shift/zoom brings in content the original
    never showed - not an edit. `reach_px`: how far the registration moved the corners (input px;
    0 after a re-framing, whose coverage mask already excludes what the edit does not show)."""
    aw, ah = prep.analysis_size
    return int(np.ceil(reach_px * prep.analysis_scale)) + 2 + int(0.01 * max(aw, ah))


def intensity_changed(prep: PreparedInput, normalised: np.ndarray, zone: np.ndarray, border: int,
                      cov_s: np.ndarray | None, cfg: MarkerConfig) -> np.ndarray:
    """Pixels of the colour-fitted edit (analysis size) whose channel lies outside the original's
    local 3x3 range by more than change_threshold - outside the dot `zone`, the `border` band and
    what the edit does not show (`cov_s`: what it shows, after a re-framing) - opened by 3x3."""
    lo, hi = prep.local_range()
    e = cv2.GaussianBlur(normalised, (3, 3), 0)
    # how far each channel lies outside the original's local range, in uint8: cv2.subtract saturates a
    # channel inside the range to 0, which the threshold reads as the int16 difference's negative
    excess = max_channel(cv2.max(cv2.subtract(lo, e), cv2.subtract(e, hi)))
    changed = excess > cfg.change_threshold
    changed &= ~zone
    changed[:border, :] = changed[-border:, :] = False
    changed[:, :border] = changed[:, -border:] = False
    if cov_s is not None:
        changed &= cov_s
    return cv2.morphologyEx(changed.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8)) > 0


def regions_to_input_px(regions: list[dict], s: float) -> list[dict]:
    """The regions (found at the analysis size, scale `s`) reported in input pixels, in place."""
    for r in regions:
        r["bbox"] = [int(round(v / s)) for v in r["bbox"]]
        r["centroid"] = [round(v / s, 1) for v in r["centroid"]]
        r["area_px"] = int(round(r["area_px"] / (s * s)))
    return regions


def changed_regions(changed: np.ndarray, moved: np.ndarray, original: np.ndarray, edited: np.ndarray,
                    cfg: MarkerConfig, area_total: int) -> list[dict]:
    """Large changed regions, each labelled new_object (colours not present around it) or altered."""
    min_area = cfg.region_min_frac * area_total
    if np.count_nonzero(changed) < min_area:
        return []  # a clean edit: no region can be large enough
    # A warp changes thin bands along every edge it moves: group changed pixels that lie close
    # together into one region, but judge its size by the changed pixels themselves.
    g = cfg.region_group_px
    grouped = cv2.dilate(changed.astype(np.uint8), np.ones((2 * g + 1, 2 * g + 1), np.uint8)) if g > 0 else changed.astype(np.uint8)
    n, labels, stats, cents = cv2.connectedComponentsWithStats(grouped, connectivity=8)
    labels = np.where(changed, labels, 0)
    counts = np.bincount(labels[changed], minlength=n)
    out = []
    h, w = changed.shape
    for i in range(1, n):
        x, y, bw, bh, _ = (int(v) for v in stats[i])
        area = int(counts[i])
        if area < min_area:
            continue
        # Colour novelty: share of the region's edited pixels whose (coarse) colour is rare in the
        # original around it. A new object brings new colours; a distortion reshuffles old ones.
        mx, my = bw // 2 + 4, bh // 2 + 4
        x0, y0, x1, y1 = max(0, x - mx), max(0, y - my), min(w, x + bw + mx), min(h, y + bh + my)
        reg = labels[y0:y1, x0:x1] == i
        q_orig = (original[y0:y1, x0:x1] // 32).astype(np.int32)
        q_edit = (edited[y0:y1, x0:x1] // 32).astype(np.int32)
        code_o = (q_orig[..., 0] * 64 + q_orig[..., 1] * 8 + q_orig[..., 2]).ravel()
        code_e = (q_edit[..., 0] * 64 + q_edit[..., 1] * 8 + q_edit[..., 2])[reg]
        hist = np.bincount(code_o, minlength=512).astype(np.float64)
        # tolerate one quantisation step: smear the histogram over neighbouring bins
        hist3 = hist.reshape(8, 8, 8)
        sm = hist3.copy()
        for ax in range(3):
            sm += np.roll(hist3, 1, axis=ax) + np.roll(hist3, -1, axis=ax)
        rare = sm.ravel()[code_e] < 0.002 * code_o.size
        novelty = float(rare.mean()) if rare.size else 0.0
        # evidence: how much of the region the flow test found (a warp) rather than the intensity test
        moved_share = float(moved[y0:y1, x0:x1][reg].mean())
        out.append({"bbox": [x, y, bw, bh], "area_px": area, "centroid": [round(float(cents[i][0]), 1), round(float(cents[i][1]), 1)],
                    "novelty": round(novelty, 3), "moved_share": round(moved_share, 3),
                    "kind": "new_object" if novelty >= cfg.novel_colour_frac else "altered"})
    return out
