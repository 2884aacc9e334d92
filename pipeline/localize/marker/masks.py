"""The marker masks: pixels of the marker's neon colour (`neon_mask`) that also became greener than
the original (`green_change`: strong and faint masks, and the pixels greener than the original's
neighbourhood), closed by 3x3 within their bounding box (`close3`)."""
from __future__ import annotations

import cv2
import numpy as np

from .config import MarkerConfig
from .prepared import PreparedInput


def greenness(img: np.ndarray) -> np.ndarray:
    """G - max(R, B) per pixel (int16)."""
    i = img.astype(np.int16, copy=False)
    return i[..., 1] - np.maximum(i[..., 0], i[..., 2])


def green_change(prep: PreparedInput, registered: np.ndarray, colour_M: np.ndarray, registered_n: np.ndarray | None,
                 neon_e: np.ndarray, covered: np.ndarray | None,
                 cfg: MarkerConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(gain, strong, faint, beyond): how much greener each pixel became (int16: G - max(R, B) of the
    colour-fitted edit minus the original's), the strong marker mask (neon and greener by
    min_green_gain) and the faint one (G rose by faint_green_gain, more than R and B did, and the
    pixel became greener by as much), uint8 0/255, both zero where the edit shows no input; and the
    strong pixels that are also greener than the original's 3x3 around them (uint8 0/1: a dot
    needs some, see find_blobs; None when cfg.min_green_gain_local is None).

    Only pixels that can pass either test are computed - neon ones, and those whose G rose by the
    faint gain - plus one pixel around them (the closings after this reach that far); gain is 0
    elsewhere, which no later test reads. On a clean edit that is the dot and a few edge pixels,
    not 0.9 million int16 triples (the dense computation is used when many pixels qualify).

    `registered_n` is the colour-fitted edit (cv2.transform(registered, colour_M)) when it was made
    already; else only its G channel is made whole, and its pixels where they are read (the same
    values: cv2.transform works pixel by pixel; 0.9 against 2.1 ms at 1280x720)."""
    original = prep.rgb
    h, w = original.shape[:2]
    g_n = (cv2.extractChannel(registered_n, 1) if registered_n is not None else
           cv2.transform(cv2.extractChannel(registered, 1), np.ascontiguousarray(colour_M[1:2, [1, 3]])))
    dg_up = cv2.subtract(g_n, prep.green())  # saturates at 0
    cand = cv2.bitwise_or(cv2.inRange(dg_up, cfg.faint_green_gain, 255), neon_e)
    cand = cv2.dilate(cand, np.ones((3, 3), np.uint8))
    if cv2.countNonZero(cand) > 0.15 * h * w:
        if registered_n is None:
            registered_n = cv2.transform(registered, colour_M)
        rn, on = registered_n.reshape(-1, 3).astype(np.int16), original.reshape(-1, 3).astype(np.int16)
        idx = slice(None)
    else:
        # the flat indices np.flatnonzero(cand) gives, ~10x quicker (it was ~2.5 ms at 1280x720)
        pts = cv2.findNonZero(cand)
        pts = np.zeros((0, 2), np.int32) if pts is None else pts.reshape(-1, 2)
        idx = pts[:, 1].astype(np.int64) * w + pts[:, 0]
        rn = (registered_n.reshape(-1, 3)[idx] if registered_n is not None else
              cv2.transform(registered.reshape(-1, 3)[idx].reshape(-1, 1, 3), colour_M).reshape(-1, 3)).astype(np.int16)
        on = original.reshape(-1, 3)[idx].astype(np.int16)
    g_e = greenness(rn)
    g = g_e - greenness(on)
    d = rn - on
    st = (neon_e.reshape(-1)[idx] > 0) & (g >= cfg.min_green_gain)
    fa = st | ((g >= cfg.faint_green_gain) & (d[:, 1] >= cfg.faint_green_gain) & (d[:, 1] > d[:, 0]) & (d[:, 1] > d[:, 2]))
    beyond = None
    if cfg.min_green_gain_local is not None:
        # greener than the original anywhere within a pixel, too: resampling (a zoom, a re-framing)
        # blends a thin dark line on a green object with the bright green beside it - greener than
        # the original at that pixel, never greener than its neighbourhood; a drawn dot is
        beyond = np.zeros(h * w, np.uint8)
        if st.any():
            i_st = idx[st] if not isinstance(idx, slice) else np.flatnonzero(st)    # the strong pixels only
            beyond[i_st] = (g_e[st] - local_max_greenness(original, i_st)) >= cfg.min_green_gain_local
    if covered is not None:
        cv_ = covered.reshape(-1)[idx]
        st &= cv_
        fa &= cv_
    gain = np.zeros(h * w, np.int16)
    strong = np.zeros(h * w, np.uint8)
    faint = np.zeros(h * w, np.uint8)
    gain[idx] = g
    strong[idx] = st.astype(np.uint8) * 255
    faint[idx] = fa.astype(np.uint8) * 255
    return gain.reshape(h, w), strong.reshape(h, w), faint.reshape(h, w), None if beyond is None else beyond.reshape(h, w)


def local_max_greenness(original: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """The original's greenness (int16), max over the 3x3 around each flat index in `idx`, edge
    pixels replicated - gathered at those pixels only (they are the few strong marker pixels)."""
    H, W = original.shape[:2]
    ys, xs = np.divmod(idx, W)
    flat = original.reshape(-1, 3)
    best = None
    for dy in (-1, 0, 1):
        yy = np.clip(ys + dy, 0, H - 1) * W
        for dx in (-1, 0, 1):
            g = greenness(flat[yy + np.clip(xs + dx, 0, W - 1)])
            best = g if best is None else np.maximum(best, g)
    return best


def close3(mask: np.ndarray) -> np.ndarray:
    """cv2.morphologyEx(mask, MORPH_CLOSE, 3x3) > 0, computed within the mask's bounding box and
    2 px around it only (the same result: the dilation reaches 1 px past the box and the erosion
    reads 1 px past that; the box is usually a dot or two, the frame 0.9 million pixels)."""
    H, W = mask.shape
    x, y, bw, bh = cv2.boundingRect(mask)
    out = np.zeros((H, W), bool)
    if bw == 0 or bh == 0:
        return out
    x0, y0, x1, y1 = max(0, x - 2), max(0, y - 2), min(W, x + bw + 2), min(H, y + bh + 2)
    out[y0:y1, x0:x1] = cv2.morphologyEx(mask[y0:y1, x0:x1], cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8)) > 0
    return out


def neon_mask(hsv: np.ndarray, cfg: MarkerConfig) -> np.ndarray:
    """uint8 mask of the marker's colour (the HSV box of the config)."""
    return cv2.inRange(hsv, (cfg.hue_range[0], cfg.min_saturation, cfg.min_value), (cfg.hue_range[1], 255, 255))
