"""The marker out of view: a dot where the edit shows no input pixel (padding, an out-painted
margin: `margin_dots`), or a dot cut by the edge of what the edit shows (`near_uncovered`)."""
from __future__ import annotations

import cv2
import numpy as np

from ..registration import shrink
from .candidates import find_blobs
from .config import MarkerConfig
from .masks import neon_mask


def near_uncovered(b: dict, covered: np.ndarray, margin_px: float) -> bool:
    """Whether a dot's disk (plus a margin) reaches input pixels the edit does not show: it was cut
    by the edit's edge, so its centre is not where the model meant it."""
    H, W = covered.shape
    r = np.sqrt(b["area_px"] / np.pi) + margin_px
    u, v = b["pixel"]
    x0, x1 = int(max(0, np.floor(u - r))), int(min(W, np.ceil(u + r) + 1))
    y0, y1 = int(max(0, np.floor(v - r))), int(min(H, np.ceil(v + r) + 1))
    yy, xx = np.mgrid[y0:y1, x0:x1]
    disk = (xx - u) ** 2 + (yy - v) ** 2 <= r * r
    return bool((~covered[y0:y1, x0:x1] & disk).any())


def margin_dots(edited: np.ndarray, warp: np.ndarray, w: int, h: int, cfg: MarkerConfig, area_total: int) -> list[dict]:
    """Neon dots in the part of the edited image that shows no input pixel (padding, an out-painted
    margin), in input-grid pixels. There is no original to compare with, so colour and shape only."""
    he, we = edited.shape[:2]
    s = min(1.0, 640.0 / we)
    sz = (max(16, int(round(we * s))), max(16, int(round(he * s))))
    # input-grid warp -> edit pixels at this size: x_e = S (warp x) with S = (edit size / input size)
    G = np.diag([sz[0] / w, sz[1] / h]) @ warp
    inside = cv2.warpAffine(np.full((h, w), 255, np.uint8), G, sz, flags=cv2.INTER_NEAREST,
                            borderMode=cv2.BORDER_CONSTANT, borderValue=0) > 0
    outside = cv2.erode((~inside).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    if not outside.any():
        return []   # a crop: every edit pixel shows input (and the edit's shrunk copy is not needed)
    e = shrink(edited, sz) if s < 1.0 else edited
    neon = (neon_mask(cv2.cvtColor(e, cv2.COLOR_RGB2HSV), cfg) > 0) & outside
    if not neon.any():
        return []
    # blob sizes judged as fractions of the edit's own area at this size
    dots, _ = find_blobs(neon, np.full(neon.shape, 100, np.int16), cfg, sz[0] * sz[1])
    Gi = cv2.invertAffineTransform(G)
    out = []
    for b in dots:
        x, y = Gi @ np.array([b["pixel"][0], b["pixel"][1], 1.0])
        out.append({"pixel": [round(float(x), 1), round(float(y), 1)], "edit_pixel": [round(b["pixel"][0] / s, 1), round(b["pixel"][1] / s, 1)],
                    "area_px": int(round(b["area_px"] / (s * s)))})
    return out


def margin_wins(margin: list[dict], dots: list[dict], edited: np.ndarray, warp: np.ndarray | None, w: int, h: int,
                cfg: MarkerConfig) -> bool:
    """Whether a dot in the margin outweighs the scene's best dot: beside a speck on the scene (a few
    px of JPEG/WebP green on a green edge) it is the model's marker in the margin, the speck no
    marker of comparable weight. Areas compared in input px (the margin's were in edit px)."""
    return bool(margin and dots) and dots[0]["area_px"] < cfg.ambiguous_ratio * max(
        m["area_px"] for m in margin) / max(1e-9, abs(float(np.linalg.det(np.diag([edited.shape[1] / w, edited.shape[0] / h])
                                                                         @ warp[:, :2]))))
