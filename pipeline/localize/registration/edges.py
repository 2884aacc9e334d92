"""The judge between candidate warps: correlation of gradient magnitudes under a warp, sharper
than grey correlation on scenes of flat surfaces (a 1 % scale error hardly changes grey values)."""
from __future__ import annotations

import cv2
import numpy as np

from .grey import Grey, edit_source, scaled_size


def gradmag(x: np.ndarray) -> np.ndarray:
    """Sobel gradient magnitude (float32)."""
    return cv2.magnitude(cv2.Sobel(x, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(x, cv2.CV_32F, 0, 1, ksize=3))


def input_gradmag(go: Grey, size: tuple[int, int]) -> np.ndarray:
    """The input's blurred gradient magnitude at `size`, made once (kept in the `Grey`'s memo)."""
    key = ("gradmag", size)
    if key not in go.memo:
        go.memo[key] = gradmag(cv2.GaussianBlur(go.at(size).astype(np.float32), (0, 0), 1.0))
    return go.memo[key]


def edge_residual(original, edited, A: np.ndarray, max_px: int = 480,
                  edited_grey: np.ndarray | None = None, erode: int = 11) -> float:
    """1 - correlation of gradient magnitudes under A (input px -> raw edit px): sharper than grey
    correlation on scenes of flat surfaces, where a 1 % scale error hardly changes the grey values.
    Images or `Grey` copies."""
    go = original if isinstance(original, Grey) else Grey(original)
    ge = edited if isinstance(edited, Grey) else Grey(edited if edited_grey is None else edited_grey)
    h, w = go.shape
    size, s = scaled_size(w, h, max_px)
    src, Ws = edit_source(ge, A @ np.diag([1 / s, 1 / s, 1.0]))
    b = cv2.warpAffine(src.astype(np.float32), Ws, size, flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderValue=-1.0)
    m = cv2.erode((b >= 0).astype(np.uint8), np.ones((erode, erode), np.uint8)) > 0
    x, y = input_gradmag(go, size)[m], gradmag(cv2.GaussianBlur(np.maximum(b, 0), (0, 0), 1.0))[m]
    if x.size < 100:
        return float("inf")
    x, y = x - x.mean(), y - y.mean()
    return float(1 - (x * y).sum() / max(1e-9, np.sqrt((x * x).sum() * (y * y).sum())))
