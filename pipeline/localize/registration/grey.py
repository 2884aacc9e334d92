"""Grey copies and resampling: one grey copy per image and size (`Grey`), area-filtered shrinking
that stays on OpenCV's fast whole-factor path (`shrink`), the per-axis resize onto the input grid,
and the sizes the registration works at."""
from __future__ import annotations

import cv2
import numpy as np


class Grey:
    """A grey copy of an image and its area-filtered smaller copies, each made once: one
    registration asks for the same sizes several times (coarse look, ECC, keypoints, flow, residuals)."""
    ndim = 2

    def __init__(self, img: np.ndarray):
        self.full = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
        self.shape = self.full.shape
        self._at: dict[tuple[int, int], np.ndarray] = {}
        self.memo: dict = {}           # derived arrays (gradients) keyed by their parameters

    def at(self, size: tuple[int, int]) -> np.ndarray:
        if size == (self.shape[1], self.shape[0]):
            return self.full
        g = self._at.get(size)
        if g is None:
            # (not by way of the half-size copy, though OpenCV's 2x area filter is ~10x quicker than
            # its 4x: within a grey level, but the fast path's ECC input changed and two editsim
            # distorted_region refusals became ok - docs/registration.md, fourth round)
            g = self._at[size] = shrink(self.full, size)
        return g


def shrink(img: np.ndarray, size: tuple[int, int], rest: int = cv2.INTER_LINEAR) -> np.ndarray:
    """`img` at a smaller `size`, area-filtered. OpenCV's area filter is fast for whole-number
    factors only (1280 -> 640 grey 0.04 ms, 1280 -> 480 1.6 ms; a 1024x1024 colour edit to 720 px
    7-9 ms): the largest whole factor by area, the rest (< 2x) by `rest` (bilinear by default)."""
    h, w = img.shape[:2]
    if (w, h) == tuple(size):
        return img
    k = int(min(w / size[0], h / size[1]))
    if k >= 1 and w == size[0] * k and h == size[1] * k:
        return cv2.resize(img, size, interpolation=cv2.INTER_AREA)
    if k >= 2 and (w % k or h % k):
        return _blocks_then_rest(img, k, size, rest)
    if k >= 2:
        img = cv2.resize(img, (w // k, h // k), interpolation=cv2.INTER_AREA)
    return cv2.resize(img, size, interpolation=rest)


def _blocks_then_rest(img: np.ndarray, k: int, size: tuple[int, int], rest: int) -> np.ndarray:
    """shrink() where the image is no whole number of k x k blocks (1024 px by 3; asked for 341 px,
    the area filter takes its slow path: 2.6 ms for a 1024x1024 grey edit): the mean of each whole
    block, then the rest by `rest` onto the geometry cv2.resize(img, size) has - result pixel u shows
    source x = (u + 0.5) w / size - 0.5, and block j's centre is source x = k j + (k - 1) / 2."""
    h, w = img.shape[:2]
    small = cv2.resize(img[: h // k * k, : w // k * k], (w // k, h // k), interpolation=cv2.INTER_AREA)
    M = np.array([[w / (size[0] * k), 0.0, (0.5 * w / size[0] - 0.5 - (k - 1) / 2) / k],
                  [0.0, h / (size[1] * k), (0.5 * h / size[1] - 0.5 - (k - 1) / 2) / k]])
    return cv2.warpAffine(small, M, size, flags=rest | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REPLICATE)


def grey_small(img, size: tuple[int, int]) -> np.ndarray:
    """The grey copy of an image (or a `Grey`'s copy) at `size`, area-filtered."""
    if isinstance(img, Grey):
        return img.at(size)
    g = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    return cv2.resize(g, size, interpolation=cv2.INTER_AREA) if (g.shape[1], g.shape[0]) != size else g


def scaled_size(w: int, h: int, max_px: int) -> tuple[tuple[int, int], float]:
    """((w, h) of a copy at most max_px wide, never below 16 px), and its scale."""
    s = min(1.0, max_px / w)
    return (max(16, int(round(w * s))), max(16, int(round(h * s)))), s


def map_to_input_grid(edited: np.ndarray, width: int, height: int) -> np.ndarray:
    """Resize an editor's output to the input size, per axis (editors change size and aspect)."""
    if edited.shape[1] == width and edited.shape[0] == height:
        return edited
    shrink = edited.shape[1] * edited.shape[0] > width * height
    return cv2.resize(edited, (width, height), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)


def coarse_size(w: int, h: int, width: int = 64) -> tuple[int, int]:
    return width, max(8, int(round(width * h / w)))


def edit_source(ge: Grey, Ws: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The edit's grey copy to warp by Ws (analysis px -> edit px) and Ws in that copy's pixels:
    where the edit shows the input magnified, an area-shrunk copy (a warp alone would alias)."""
    he, we = ge.shape
    c = float(np.sqrt(abs(np.linalg.det(Ws[:, :2]))))
    if c <= 1.25:
        return ge.full, Ws
    src = ge.at((max(16, int(round(we / c))), max(16, int(round(he / c)))))
    return src, np.diag([src.shape[1] / we, src.shape[0] / he]) @ Ws
