"""Map an editor's output onto the input's pixel grid without assuming how it was framed.

Fast path (what nearly every edit needs): resize per axis to the input size, then an affine ECC
registration for the few-pixel shift/zoom editors add. Its residual is 1 - ECC's correlation
coefficient (zero-mean, normalised, so a global lighting change does not raise it). When the fast
path does not converge, leaves a wild warp or a residual above `max_fast_residual`, the edit was
re-framed (centre-cropped to a square, padded/letterboxed, re-framed to 3:2 or 16:9, zoomed,
slightly rotated): keypoints matched between the input and the raw edited image give a
RANSAC similarity (crop, pad, zoom and rotation are all similarities: editors keep square pixels),
refined by an affine fitted to the motion of the input's corners (Lucas-Kanade). Which one was used, its residual and how much of the input the edit covers
are reported (`Registration`).

Feature backends are a registry (`FEATURES`): ORB (default: the fastest, see docs/registration.md
for the measured comparison) and SIFT. AKAZE is not in OpenCV 5's main modules (it moved to
opencv_contrib), so it is not offered.

Convention: `warp` (2x3) maps input-grid pixels x to pixels of the edited image resized per axis
to the input size (the "resized grid"), as `registered(x) = resized(warp @ [x, 1])`.
"""
from __future__ import annotations

import functools
import time
from dataclasses import dataclass, field, replace
from typing import Callable

import cv2
import numpy as np


@dataclass(frozen=True)
class RegistrationConfig:
    ecc: bool = True
    max_px: int = 320                 # ECC works on copies at most this wide
    max_fast_residual: float = 0.12   # 1 - ECC cc above this: try the feature path (clean edits: < 0.05)
    features: str = "orb"             # key of FEATURES; "" disables the feature path
    feature_px: int = 480             # keypoints on copies at most this wide, this many (640 px / 2000: 2x the time)
    n_features: int = 1000
    retry_below_inliers: int = 25     # fewer inliers than this (or none): keypoints again at retry_px / retry_features
    retry_px: int = 640               # (a fit to few inliers at 480 px can be off by 10-30 px at the far corners);
    retry_features: int = 2000        # that estimate is kept unless it has fewer inliers
    ratio: float = 0.8                # Lowe's ratio test
    ransac_px: float = 3.0            # at the feature scale
    min_inliers: int = 12
    min_coverage: float = 0.25        # of the input: less than this shown by the edit is no registration
    better_by: float = 0.02           # the feature path must lower the residual by this much to win
    min_coarse_ncc: float = 0.7       # below this at 64 px wide the per-axis resize is far off: skip the fast ECC
    refine_iterations: int = 30       # ECC from the keypoint estimate (already within a pixel or two)
    flow_px: int = 640                # the refinement of the keypoint estimate works at this width
    # "lk": pyramidal Lucas-Kanade on corners of the input (goodFeaturesToTrack), an affine fitted to
    # their motion - corners have no aperture problem, and a pass costs ~2-4 ms; "dis": an affine fitted
    # to dense DIS flow (the earlier method: ~12 ms a pass at finest scale 1, and its affine fit sees the
    # aperture problem on flat-shaded scenes, hence flow_fit="both")
    refine: str = "lk"
    lk_corners: int = 1500            # corners of the input at flow_px: at most this many, quality level and
    lk_quality: float = 0.001         # spacing low enough that flat-shaded scenes (few strong corners) give
    lk_min_distance: int = 4          # a few hundred (600 / 0.005 / 6: 5 of 40 square crops > 1 px off)
    lk_win: int = 21                  # LK window (px at flow_px; 15: the 640x480 square crop was off by 0.5 px
    lk_levels: int = 2                # and refused) and pyramid levels: a keypoint fit is within a few px
    lk_min_points: int = 20           # fewer tracked corners than this (after trimming): no fit
    flow_passes: int = 2              # another pass only when the first moved the estimate by more than
    flow_again_px: float = 0.25       # this (px at the flow's scale, at the far corners): a poor keypoint fit
                                      # (lk: a third pass changed no pick on 100 tasks x crop/pad/3:2; dis needed
                                      # 3 - pad_square task 048 - so set flow_passes=3 with refine="dis")
    flow_preset: int = cv2.DISOPTICAL_FLOW_PRESET_FAST
    # DIS settings over the preset (None: the preset's): an affine is fitted to the flow, so the
    # variational smoothing is not needed, but the finest pyramid level matters (FAST's finest is 1/4
    # of the image: too coarse to place edges within a pixel)
    flow_finest_scale: int | None = 1
    flow_patch: int | None = None
    flow_stride: int | None = None
    flow_gd_iterations: int | None = None
    flow_vr_iterations: int | None = 0
    flow_fit: bool | str = "both"     # affine fitted to the whole flow (False), along the gradient (True), both
                                      # (each a candidate; the chain goes on from the one edges agree with best)
    edge_px: int = 480                # the gradient correlation that picks the refinement, at this width (320: too coarse)
    edge_erode: int = 11              # ...over what the warped edit shows less this band (px at edge_px): the blur and
                                      # Sobel ring at the edit's edge must be outside it (5: that ring decided the
                                      # pick; a keypoint fit 1.5 px off beat a flow fit 0.3 px off on square crops)
    precheck_px: int = 160            # ECC at this width first (20 iterations, ~2 ms): a re-framing that got past the
    precheck_iterations: int = 15     # coarse look leaves an implausible warp here, and the full ECC (up to 60
                                      # iterations at max_px, ~35 ms when it does not converge) is skipped; 0: off
    precheck_below_ncc: float = 0.95  # ...only when the coarse look is below this (clean edits read >= 0.97: as before)
    keypoints_first_aspect: float = 0.02  # |log| of the edit's aspect over the input's above this (and the coarse look
                                          # in the precheck's range): keypoints before the precheck, see register_edit


@dataclass
class Registration:
    kind: str                               # "identity", "resize", "resize+ecc", "orb+ecc", "sift+ecc", "orb"...
    warp: np.ndarray | None                 # 2x3, input grid -> resized grid (None = identity)
    residual: float                         # 1 - ECC correlation at the final warp (nan when not measured)
    coverage: float = 1.0                   # share of the input grid the edit shows
    n_inliers: int | None = None            # feature path only
    fast_residual: float | None = None      # the fast path's residual, when the feature path ran
    ms: float = 0.0
    tried: list[str] = field(default_factory=list)

    @property
    def reframed(self) -> bool:
        return self.kind.split("+")[0] in FEATURES

    def summary(self) -> dict:
        r = lambda v: None if v is None or not np.isfinite(v) else round(float(v), 4)  # noqa: E731
        return {"kind": self.kind, "residual": r(self.residual), "coverage": r(self.coverage),
                "n_inliers": self.n_inliers, "fast_residual": r(self.fast_residual), "ms": round(self.ms, 2),
                "tried": list(self.tried)}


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


APPLY_REST = cv2.INTER_LINEAR   # how apply_warp shrinks a magnified edit by the part of c below a whole factor


def _grey_small(img, size: tuple[int, int]) -> np.ndarray:
    if isinstance(img, Grey):
        return img.at(size)
    g = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    return cv2.resize(g, size, interpolation=cv2.INTER_AREA) if (g.shape[1], g.shape[0]) != size else g


def _size(w: int, h: int, max_px: int) -> tuple[tuple[int, int], float]:
    s = min(1.0, max_px / w)
    return (max(16, int(round(w * s))), max(16, int(round(h * s)))), s


def map_to_input_grid(edited: np.ndarray, width: int, height: int) -> np.ndarray:
    """Resize an editor's output to the input size, per axis (editors change size and aspect)."""
    if edited.shape[1] == width and edited.shape[0] == height:
        return edited
    shrink = edited.shape[1] * edited.shape[0] > width * height
    return cv2.resize(edited, (width, height), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)


def _scale_warp(warp: np.ndarray, sx: float, sy: float) -> np.ndarray:
    """A warp on a copy scaled by (sx, sy) -> the same warp at full size (and back with 1/s)."""
    w = warp.astype(np.float64).copy()
    w[0, 2] /= sx
    w[1, 2] /= sy
    w[0, 1] *= sy / sx
    w[1, 0] *= sx / sy
    return w


def ecc_affine(original: np.ndarray, resized: np.ndarray, init: np.ndarray | None = None, max_px: int = 320,
               mask: np.ndarray | None = None, iterations: int = 60) -> tuple[np.ndarray | None, float]:
    """ECC affine warp W (2x3, full-size pixels) with resized(W x) ~ original(x), and its correlation
    coefficient (-1..1); (None, nan) if it does not converge."""
    h, w = original.shape[:2]
    s = min(1.0, max_px / w)
    size = (max(16, int(round(w * s))), max(16, int(round(h * s))))
    a = _grey_small(original, size).astype(np.float32)
    b = _grey_small(resized, size).astype(np.float32)
    sx, sy = size[0] / w, size[1] / h
    w0 = np.eye(2, 3, dtype=np.float32) if init is None else _scale_warp(init, 1 / sx, 1 / sy).astype(np.float32)
    m = None if mask is None else cv2.resize(mask.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST)
    try:
        cc, warp = cv2.findTransformECC(a, b, w0, cv2.MOTION_AFFINE,
                                        (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, iterations, 1e-5), m, 3)
    except cv2.error:
        return None, float("nan")
    return _scale_warp(warp, sx, sy), float(cc)


def ecc_refine_raw(original: np.ndarray, edited: np.ndarray, A: np.ndarray, max_px: int = 320,
                   iterations: int = 30) -> tuple[np.ndarray | None, float]:
    """ECC affine refinement of A (input px -> raw edit px) against the raw edit, each side at about
    the same content scale (the per-axis resized grid would squash a re-framed edit's rows)."""
    h, w = original.shape[:2]
    he, we = edited.shape[:2]
    so = min(1.0, max_px / w)
    c = float(np.sqrt(abs(np.linalg.det(A[:, :2]))))        # edit px per input px
    se = min(1.0, so / max(c, 1e-6))
    a = _grey_small(original, (max(16, int(round(w * so))), max(16, int(round(h * so))))).astype(np.float32)
    b = _grey_small(edited, (max(16, int(round(we * se))), max(16, int(round(he * se))))).astype(np.float32)
    Ss = np.diag([b.shape[1] / we, b.shape[0] / he])
    Wsmall = Ss @ A @ np.diag([w / a.shape[1], h / a.shape[0], 1.0])
    try:
        cc, Wr = cv2.findTransformECC(a, b, Wsmall.astype(np.float32), cv2.MOTION_AFFINE,
                                      (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, iterations, 1e-5), None, 3)
    except cv2.error:
        return None, float("nan")
    Af = np.linalg.inv(Ss) @ Wr.astype(np.float64) @ np.diag([a.shape[1] / w, a.shape[0] / h, 1.0])
    return Af, float(cc)


def _edit_source(ge: Grey, Ws: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The edit's grey copy to warp by Ws (analysis px -> edit px) and Ws in that copy's pixels:
    where the edit shows the input magnified, an area-shrunk copy (a warp alone would alias)."""
    he, we = ge.shape
    c = float(np.sqrt(abs(np.linalg.det(Ws[:, :2]))))
    if c <= 1.25:
        return ge.full, Ws
    src = ge.at((max(16, int(round(we / c))), max(16, int(round(he / c)))))
    return src, np.diag([src.shape[1] / we, src.shape[0] / he]) @ Ws


def _grads(go: Grey, size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(gx, gy, gx^2 + gy^2) of the blurred grey copy at `size` (made once per image and size)."""
    key = ("grads", size)
    if key not in go.memo:
        af = cv2.GaussianBlur(go.at(size), (0, 0), 1.0).astype(np.float32)
        gx, gy = cv2.Sobel(af, cv2.CV_32F, 1, 0), cv2.Sobel(af, cv2.CV_32F, 0, 1)
        go.memo[key] = (gx, gy, gx * gx + gy * gy)
    return go.memo[key]


def _grad2(go: Grey, size: tuple[int, int]) -> np.ndarray:
    return _grads(go, size)[2]


def dis_flow(cfg: RegistrationConfig):
    """The DIS optical flow the refinement uses: cfg.flow_preset with the cfg.flow_* overrides."""
    d = cv2.DISOpticalFlow_create(cfg.flow_preset)
    for v, setter in ((cfg.flow_finest_scale, d.setFinestScale), (cfg.flow_patch, d.setPatchSize),
                      (cfg.flow_stride, d.setPatchStride), (cfg.flow_gd_iterations, d.setGradientDescentIterations),
                      (cfg.flow_vr_iterations, d.setVariationalRefinementIterations)):
        if v is not None:
            setter(int(v))
    return d


def flow_refine(original, edited, A: np.ndarray, max_px: int = 640,
                edited_grey: np.ndarray | None = None, preset: int = cv2.DISOPTICAL_FLOW_PRESET_FAST,
                flow=None, normal: bool | str = False):
    """Refine A (input px -> raw edit px) by an affine fitted to the DIS optical flow between the
    input and the edit warped by A (robust: passes dropping the worst residuals; textured pixels
    only). Local edits are outliers of a global fit. Images or `Grey` copies. normal=True fits the
    flow along the gradient only; "both": [full fit, normal fit] from the same flow."""
    go = original if isinstance(original, Grey) else Grey(original)
    ge = edited if isinstance(edited, Grey) else Grey(edited if edited_grey is None else edited_grey)
    h, w = go.shape
    size, s = _size(w, h, max_px)
    a = go.at(size)
    src, Ws = _edit_source(ge, A @ np.diag([1 / s, 1 / s, 1.0]))
    b = cv2.warpAffine(src, Ws, size, flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderValue=0)
    valid = cv2.warpAffine(np.full(src.shape, 255, np.uint8), Ws, size, flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
                           borderValue=0)
    flow = (flow or cv2.DISOpticalFlow_create(preset)).calc(a, b, None)
    keep = cv2.erode(valid, np.ones((17, 17), np.uint8)) > 0
    keep &= _grad2(go, size) > 20.0 ** 2
    ys, xs = np.nonzero(keep)
    if len(xs) < 200:
        return None
    step = max(1, len(xs) // 20000)
    ys, xs = ys[::step], xs[::step]
    fx, fy = flow[ys, xs, 0].astype(np.float64), flow[ys, xs, 1].astype(np.float64)
    gx, gy, g2 = (g[ys, xs].astype(np.float64) for g in _grads(go, size))
    out = []
    for nrm in ((False, True) if normal == "both" else (bool(normal),)):
        D3 = _robust_affine(xs, ys, fx, fy, gx, gy, g2, size, along_gradient=nrm)  # small input px -> small warped px
        if D3 is None:
            out.append(None)
            continue
        Ws3 = np.vstack([Ws, [0, 0, 1]])
        A_src = (Ws3 @ D3 @ np.diag([s, s, 1.0]))[:2]               # full input px -> (shrunk) edit px
        out.append(np.diag([ge.shape[1] / src.shape[1], ge.shape[0] / src.shape[0]]) @ A_src)
    return out if normal == "both" else out[0]


def _corners(go: Grey, size: tuple[int, int], cfg: RegistrationConfig) -> np.ndarray | None:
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
    size, s = _size(w, h, cfg.flow_px)
    a = go.at(size)
    src, Ws = _edit_source(ge, A @ np.diag([1 / s, 1 / s, 1.0]))
    b = cv2.warpAffine(src, Ws, size, flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderValue=0)
    valid = cv2.warpAffine(np.full(src.shape, 255, np.uint8), Ws, size, flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
                           borderValue=0)
    keep = cv2.erode(valid, np.ones((17, 17), np.uint8))       # corners whose window lies on the edit
    p0 = _corners(go, size, cfg)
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
    D3 = _robust_affine(xs, ys, fx, fy, None, None, None, size, along_gradient=False, min_n=cfg.lk_min_points)
    if D3 is None:
        return [None]
    A_src = (np.vstack([Ws, [0, 0, 1]]) @ D3 @ np.diag([s, s, 1.0]))[:2]    # full input px -> (shrunk) edit px
    return [np.diag([ge.shape[1] / src.shape[1], ge.shape[0] / src.shape[0]]) @ A_src]


def _quantile(r: np.ndarray, q: float) -> float:
    """np.percentile(r, 100 q) (its default linear interpolation) by np.partition: ~10x quicker on
    the 20000 residuals of a flow fit."""
    x = (len(r) - 1) * q
    k = int(np.floor(x))
    k1 = min(k + 1, len(r) - 1)
    p = np.partition(r, (k, k1))
    return float(p[k] + (p[k1] - p[k]) * (x - k))


def _robust_affine(xs, ys, fx, fy, gx, gy, g2, size: tuple[int, int], along_gradient: bool, min_n: int = 100) -> np.ndarray | None:
    """The affine (3x3) p -> p + flow(p) fitted to the flow at pixels (xs, ys), robustly: three passes,
    each dropping the residuals above the 80th percentile (and above 1 px, or 0.5 px along the gradient).
    along_gradient: fit the flow's component along the image gradient only - on an edge, flow along the
    edge is unobserved (the aperture problem) and DIS fills it from neighbours, which biases a full fit
    on scenes of flat surfaces whose texture is their edges.

    Solved by normal equations (6x6; numpy's lstsq, an SVD, was ~2 ms per solve and 12 solves a call)
    in coordinates centred on the image and scaled to about +-1, which keeps them well conditioned; the
    residual tests are in pixels, as before."""
    c = np.array([size[0] / 2.0, size[1] / 2.0])
    sc = max(size) / 2.0
    x, y = (xs - c[0]) / sc, (ys - c[1]) / sc
    qx, qy = x + fx / sc, y + fy / sc
    one = np.ones_like(x)
    if along_gradient:
        gn = np.sqrt(g2)
        ux, uy = gx / gn, gy / gn
        X = np.stack([ux * x, ux * y, ux, uy * x, uy * y, uy], 1)
        T = ux * qx + uy * qy
    else:
        X = np.stack([x, y, one], 1)
        T = np.stack([qx, qy], 1)
    m = np.ones(len(x), bool)
    for it in range(3):
        if m.sum() < min_n:
            return None
        Xm = X[m]
        try:
            D = np.linalg.solve(Xm.T @ Xm, Xm.T @ T[m])
        except np.linalg.LinAlgError:
            return None
        if it == 2:
            break
        e = X @ D - T
        r = (np.abs(e) if along_gradient else np.hypot(e[:, 0], e[:, 1])) * sc
        m = r < max(0.5 if along_gradient else 1.0, _quantile(r[m], 0.8))
    An = np.vstack([D.reshape(2, 3), [0, 0, 1]]) if along_gradient else np.vstack([D.T, [0, 0, 1]])
    N = np.array([[1 / sc, 0, -c[0] / sc], [0, 1 / sc, -c[1] / sc], [0, 0, 1]])
    return np.linalg.solve(N, An @ N)   # back to pixels: N^-1 An N


def register_affine(original: np.ndarray, edited: np.ndarray, max_px: int = 320) -> np.ndarray | None:
    """The fast path's ECC from identity, with its sanity bound (kept for callers of the old API)."""
    warp, _ = ecc_affine(original, edited, None, max_px)
    return warp if warp is not None and _plausible_small(warp, *original.shape[1::-1]) else None


def _plausible_small(warp: np.ndarray, w: int, h: int) -> bool:
    # Editors shift/zoom by a few percent at most on the fast path; a wild warp means ECC locked onto nonsense.
    A = warp[:, :2]
    return not (np.abs(A - np.eye(2)).max() > 0.15 or abs(warp[0, 2]) > 0.1 * w or abs(warp[1, 2]) > 0.1 * h)


def coverage_mask(warp: np.ndarray | None, w: int, h: int, size: tuple[int, int] | None = None) -> np.ndarray:
    """bool mask (at `size`, default (w, h)) of input pixels whose warped position lies on the edit."""
    size = size or (w, h)
    if warp is None:
        return np.ones((size[1], size[0]), bool)
    sx, sy = size[0] / w, size[1] / h
    ws = _scale_warp(warp, 1 / sx, 1 / sy)
    ones = np.full((size[1], size[0]), 255, np.uint8)
    return cv2.warpAffine(ones, ws, size, flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=0) > 0


def _coarse_size(w: int, h: int, width: int = 64) -> tuple[int, int]:
    return width, max(8, int(round(width * h / w)))


def coarse_ncc(a: np.ndarray, b: np.ndarray, warp: np.ndarray | None = None, width: int = 64) -> float:
    """Normalised correlation of blurred 64-px-wide grey copies (under `warp`): a 1-2 ms look at
    whether two framings agree at all (a few-% shift/zoom is about a pixel here)."""
    h, w = a.shape[:2]
    size = _coarse_size(w, h, width)
    x = cv2.GaussianBlur(_grey_small(a, size).astype(np.float32), (0, 0), 1.0)
    y = _grey_small(b, size).astype(np.float32)
    m = np.ones(size[::-1], bool)
    if warp is not None:
        ws = _scale_warp(warp, w / size[0], h / size[1])
        y = cv2.warpAffine(y, ws, size, flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderValue=-1)
        m = y >= 0
    y = cv2.GaussianBlur(y, (0, 0), 1.0)
    x, y = x[m] - x[m].mean(), y[m] - y[m].mean()
    return float((x * y).sum() / max(1e-9, np.sqrt((x * x).sum() * (y * y).sum())))


def _coverage_frac(warp: np.ndarray | None, w: int, h: int) -> float:
    return float(coverage_mask(warp, w, h, (64, max(2, int(round(64 * h / w))))).mean()) if warp is not None else 1.0


# --- feature backends ------------------------------------------------------------------------------
def _orb(cfg: RegistrationConfig):
    # a lower FAST threshold than the default 20: flat-shaded indoor scenes have few strong corners
    return cv2.ORB_create(nfeatures=cfg.n_features, fastThreshold=7, scaleFactor=1.2, nlevels=8), cv2.NORM_HAMMING


def _sift(cfg: RegistrationConfig):
    return cv2.SIFT_create(nfeatures=cfg.n_features), cv2.NORM_L2


FEATURES: dict[str, Callable[[RegistrationConfig], tuple]] = {"orb": _orb, "sift": _sift}


def _keypoints(img, size: tuple[int, int], kind: str, cfg: RegistrationConfig) -> tuple[np.ndarray, np.ndarray | None]:
    """(keypoint positions N x 2 float32, descriptors) of the grey copy at `size`; kept in a `Grey`'s
    memo (the input's are then found once, before the edit arrives)."""
    key = ("keypoints", kind, size, cfg.n_features)
    memo = img.memo if isinstance(img, Grey) else {}
    if key not in memo:
        det, _ = FEATURES[kind](cfg)
        kp, desc = det.detectAndCompute(_grey_small(img, size), None)
        memo[key] = (np.float32([k.pt for k in kp]).reshape(-1, 2), desc)
    return memo[key]


def feature_similarity(original: np.ndarray, edited: np.ndarray, cfg: RegistrationConfig = RegistrationConfig(),
                       kind: str | None = None) -> tuple[np.ndarray | None, int]:
    """RANSAC similarity M (2x3) mapping input pixels to raw edited-image pixels, and its inlier count."""
    kind = kind or cfg.features
    _, norm = FEATURES[kind](cfg)
    h, w = original.shape[:2]
    he, we = edited.shape[:2]       # images or Grey copies
    size_o, so = _size(w, h, cfg.feature_px)
    # the edit at about the same pixel count as the input's copy: its content scale is then within
    # the pyramid's reach for the framings editors produce
    se = min(1.0, np.sqrt((w * so) * (h * so) / (we * he)))
    pa_all, da = _keypoints(original, size_o, kind, cfg)
    pb_all, db = _keypoints(edited, (max(16, int(round(we * se))), max(16, int(round(he * se)))), kind, cfg)
    if da is None or db is None or len(pa_all) < cfg.min_inliers or len(pb_all) < cfg.min_inliers:
        return None, 0
    matches = cv2.BFMatcher(norm).knnMatch(da, db, k=2)
    good = [m[0] for m in matches if len(m) == 2 and m[0].distance < cfg.ratio * m[1].distance]
    # one match per edit keypoint (the closest): many input keypoints on a repeated pattern matched
    # to one edit keypoint let RANSAC agree on a zero-scale "similarity"
    best_for: dict[int, cv2.DMatch] = {}
    for m in good:
        if m.trainIdx not in best_for or m.distance < best_for[m.trainIdx].distance:
            best_for[m.trainIdx] = m
    good = list(best_for.values())
    if len(good) < cfg.min_inliers:
        return None, 0
    pa = pa_all[[m.queryIdx for m in good]]
    pb = pb_all[[m.trainIdx for m in good]]
    M, inl = cv2.estimateAffinePartial2D(pa, pb, method=cv2.RANSAC, ransacReprojThreshold=cfg.ransac_px,
                                         maxIters=2000, confidence=0.995)
    n_in = int(inl.sum()) if inl is not None else 0
    if M is None or n_in < cfg.min_inliers or not (0.2 < np.sqrt(abs(np.linalg.det(M[:, :2]))) < 5.0):
        return None, n_in
    # back to full-size pixels: x_e = (M @ [x * so, 1]) / se
    M = M.astype(np.float64)
    M[:, :2] *= so / se
    M[:, 2] /= se
    return M, n_in


def register_edit(original: np.ndarray, edited: np.ndarray, cfg: RegistrationConfig = RegistrationConfig()
                  ) -> tuple[np.ndarray | None, Registration]:
    """(edited image resized per axis to the input grid, Registration). Apply `Registration.warp`
    with `apply_warp` to get the edit on the input grid. The resized image may be None when the
    edit was re-framed (`Registration.reframed`; apply_warp then warps the raw edit)."""
    t0 = time.perf_counter()
    h, w = original.shape[:2]   # an image or its Grey copy (prepare_grey: made while the model call is in flight)
    he, we = edited.shape[:2]
    kind0 = "identity" if (he, we) == (h, w) else "resize"
    if not cfg.ecc:
        return map_to_input_grid(edited, w, h), Registration(kind0, None, float("nan"), ms=(time.perf_counter() - t0) * 1e3,
                                                             tried=[kind0])
    @functools.cache
    def edit_grey() -> Grey:   # the raw edit's grey copies: made only when they are needed
        return Grey(edited)

    aspect_changed = abs(np.log((we / he) / (w / h))) > cfg.keypoints_first_aspect
    if aspect_changed and cfg.features:
        # likely a re-framing, which needs the raw edit's grey and never the resized colour image: the
        # resized grid's grey from the raw grey (the colour resize, ~1.5 ms at 1280x720, only if the
        # fast path wins)
        resized, gr = None, Grey(map_to_input_grid(edit_grey().full, w, h))
    else:
        resized = map_to_input_grid(edited, w, h)
        gr = Grey(resized)
    go = original if isinstance(original, Grey) else Grey(original)   # one grey copy of each, each smaller copy once
    # A re-framed edit leaves ECC iterating to its limit without converging: a coarse look first
    coarse = coarse_ncc(go, gr) if cfg.features else 1.0

    @functools.cache
    def keypoints() -> tuple[np.ndarray | None, int, list[np.ndarray], list[str]]:
        """(best similarity input px -> raw edit px, its inliers, every estimate, what was tried); once."""
        ge = edit_grey()
        M, n_in = feature_similarity(go, ge, cfg)
        tried, starts = [cfg.features], [] if M is None else [M]
        if (M is None or n_in < cfg.retry_below_inliers) and cfg.retry_px:
            # few inliers: keypoints again at a finer scale; both estimates are refined and the
            # best refinement kept (more inliers is not always the better fit)
            M2, n2 = feature_similarity(go, ge, replace(cfg, feature_px=cfg.retry_px, n_features=cfg.retry_features))
            tried.append(f"{cfg.features}@{cfg.retry_px}px")
            if M2 is not None:
                starts.append(M2)
                if M is None or n2 > n_in:
                    M, n_in = M2, n2
        return M, n_in, starts, tried

    pre_failed, pre_skipped, wp = False, False, None
    uncertain = cfg.min_coarse_ncc <= coarse < cfg.precheck_below_ncc and bool(cfg.features)
    if uncertain and aspect_changed:
        # the edit's aspect ratio is not the input's and the per-axis resize does not line it up:
        # a crop, pad or re-framing, or a squashed zoom. The keypoints (needed for the first three
        # anyway) tell which: a similarity that is no small warp of the resized grid skips the ECC
        # precheck (~4 ms); anything else goes on as below.
        M = keypoints()[0]
        if M is not None and not _plausible_small(np.diag([w / we, h / he]) @ M, w, h):
            pre_failed = pre_skipped = True
    if (not pre_failed and uncertain and cfg.precheck_px and cfg.precheck_px < min(cfg.max_px, w)):
        wp, _ = ecc_affine(go, gr, None, cfg.precheck_px, iterations=cfg.precheck_iterations)
        pre_failed = wp is None or not _plausible_small(wp, w, h)

    def fast_path(init: np.ndarray | None = None) -> Registration:
        if coarse >= cfg.min_coarse_ncc:
            warp, cc = ecc_affine(go, gr, init, cfg.max_px)
        else:
            warp, cc = None, float("nan")
        ok = warp is not None and _plausible_small(warp, w, h)
        return Registration(f"{kind0}+ecc", warp if ok else None, 1 - cc if ok else float("nan"),
                            tried=[f"{kind0}+ecc" if coarse >= cfg.min_coarse_ncc else f"{kind0}(coarse ncc {coarse:.2f})"])

    def done(r: Registration) -> tuple[np.ndarray | None, Registration]:
        if r.warp is None:
            r.kind = kind0
        r.coverage = _coverage_frac(r.warp, w, h)
        out = resized if resized is not None or r.reframed else map_to_input_grid(edited, w, h)
        r.ms = (time.perf_counter() - t0) * 1e3
        return out, r

    if pre_failed:  # a re-framing: the full ECC only if the keypoints find nothing either
        fast = Registration(f"{kind0}+ecc", None, float("nan"),
                            tried=[f"{kind0}(keypoints: re-framed)" if pre_skipped else f"{kind0}+ecc@{cfg.precheck_px}px"])
    else:
        # a zoom or rotation the precheck followed: the full ECC goes on from its warp (6-10 % zoom:
        # ~14 -> ~5 ms at 1280x720, the same warp to 1e-4 px), not from identity again
        fast = fast_path(wp)
        if fast.warp is not None and fast.residual <= cfg.max_fast_residual or not cfg.features:
            return done(fast)
    # --- the edit was re-framed (or re-rendered): keypoints, then dense flow from their estimate ---
    best = fast
    M, n_in, starts, tried_kp = keypoints()
    ge = edit_grey()
    tried = fast.tried + tried_kp
    if M is not None:
        init = np.diag([w / we, h / he]) @ M          # input grid -> resized grid
        if _coverage_frac(init, w, h) >= cfg.min_coverage:
            # refine with an affine fitted to the motion left after the keypoint estimate (LK on the
            # input's corners, or dense flow; at <= 640 px; another pass only when one moved the
            # estimate by more than flow_again_px).
            # Each pass is a candidate beside the keypoint estimate; the one under which edges agree
            # best (gradient correlation) is kept: a pass can diverge from a poor keypoint fit on
            # flat-shaded scenes. ECC from the keypoint estimate drifted by ~1 % in scale there.
            cands = []
            s_flow = min(1.0, cfg.flow_px / w)
            edge: dict[int, tuple[np.ndarray, float]] = {}   # by id, holding the array (no id reuse)

            def score(A: np.ndarray) -> float:
                if id(A) not in edge:
                    edge[id(A)] = (A, _edge_residual(go, ge, A, cfg.edge_px, erode=cfg.edge_erode))
                return edge[id(A)][1]
            for M0 in starts:
                cands.append((cfg.features, M0))
                Ar = M0
                for _ in range(cfg.flow_passes):
                    fits = (lk_refine(go, ge, Ar, cfg) if cfg.refine == "lk" else
                            flow_refine(go, ge, Ar, cfg.flow_px, flow=dis_flow(cfg), normal=cfg.flow_fit))
                    fits = [f for f in (fits if isinstance(fits, list) else [fits]) if f is not None
                            and _corner_shift_px(f, M0, we, he) * w / we < 0.04 * w]  # lost: tens of px
                    if not fits:
                        break
                    for f in fits:
                        if _corner_shift_px(f, M0, we, he) * w / we < 0.02 * w:
                            cands.append((f"{cfg.features}+flow", f))
                    nxt = min(fits, key=score) if len(fits) > 1 else fits[0]
                    moved = _corner_shift_px(np.linalg.solve(np.vstack([nxt, [0, 0, 1]]), np.vstack([Ar, [0, 0, 1]]))[:2],
                                             np.eye(2, 3), w, h) * s_flow
                    Ar = nxt
                    if moved <= cfg.flow_again_px:
                        break
            if len(cands) > 1:
                kind, A_best = min(cands, key=lambda c: score(c[1]))
            else:
                kind, A_best = cands[0]
            cand = Registration(kind, np.diag([w / we, h / he]) @ A_best, float("nan"), n_inliers=n_in)
            cand.residual = _residual(go, gr, cand.warp, cfg.max_px)
            if not np.isfinite(best.residual) or cand.residual < best.residual - cfg.better_by:
                best = cand
                best.fast_residual = fast.residual
    if best is fast and pre_failed:  # the keypoints found nothing: what the full ECC makes of it, as before
        fast = best = fast_path()
        tried = tried + fast.tried
        if fast.warp is None:
            best.kind = kind0
    best.tried = tried
    return done(best)


def _corner_shift_px(a: np.ndarray, b: np.ndarray, w: int, h: int) -> float:
    c = np.array([[0, 0, 1], [w, 0, 1], [0, h, 1], [w, h, 1]], float)
    return float(np.abs(c @ a.T - c @ b.T).max())


def _residual(original: np.ndarray, resized: np.ndarray, warp: np.ndarray, max_px: int) -> float:
    """1 - normalised correlation of the grey images under `warp`, over the covered part."""
    h, w = original.shape[:2]
    s = min(1.0, max_px / w)
    size = (max(16, int(round(w * s))), max(16, int(round(h * s))))
    a = _grey_small(original, size).astype(np.float32)
    b = _grey_small(resized, size).astype(np.float32)
    ws = _scale_warp(warp, 1 / (size[0] / w), 1 / (size[1] / h))
    bw = cv2.warpAffine(b, ws, size, flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderValue=np.nan)
    m = np.isfinite(bw)
    if m.sum() < 100:
        return float("nan")
    x, y = a[m] - a[m].mean(), bw[m] - bw[m].mean()
    return float(1 - (x * y).sum() / max(1e-9, np.sqrt((x * x).sum() * (y * y).sum())))


def _gradmag(x: np.ndarray) -> np.ndarray:
    return cv2.magnitude(cv2.Sobel(x, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(x, cv2.CV_32F, 0, 1, ksize=3))


def _gradmag_of_input(go: Grey, size: tuple[int, int]) -> np.ndarray:
    key = ("gradmag", size)
    if key not in go.memo:
        go.memo[key] = _gradmag(cv2.GaussianBlur(go.at(size).astype(np.float32), (0, 0), 1.0))
    return go.memo[key]


def prepare_grey(original: np.ndarray, cfg: RegistrationConfig = RegistrationConfig()) -> Grey:
    """The input's grey copy with everything register_edit derives from the input alone made now:
    the smaller copies, its keypoints, its corners and its gradients (~8 ms at 1280x720). Made while
    the model call is in flight, these are off the time between the answer and the marker; the
    registration is the same whether they were made here or on demand."""
    go = original if isinstance(original, Grey) else Grey(original)
    h, w = go.shape
    go.at(_coarse_size(w, h))                       # the coarse look and the ECCs' copies
    for px in (cfg.precheck_px, cfg.max_px):
        if px:
            go.at(_size(w, h, px)[0])
    if cfg.ecc and cfg.features:                    # the re-framed path's (each makes its own copy)
        _keypoints(go, _size(w, h, cfg.feature_px)[0], cfg.features, cfg)
        _corners(go, _size(w, h, cfg.flow_px)[0], cfg)
        _gradmag_of_input(go, _size(w, h, cfg.edge_px)[0])
    return go


def _edge_residual(original, edited, A: np.ndarray, max_px: int = 480,
                   edited_grey: np.ndarray | None = None, erode: int = 11) -> float:
    """1 - correlation of gradient magnitudes under A (input px -> raw edit px): sharper than grey
    correlation on scenes of flat surfaces, where a 1 % scale error hardly changes the grey values.
    Images or `Grey` copies."""
    go = original if isinstance(original, Grey) else Grey(original)
    ge = edited if isinstance(edited, Grey) else Grey(edited if edited_grey is None else edited_grey)
    h, w = go.shape
    size, s = _size(w, h, max_px)
    src, Ws = _edit_source(ge, A @ np.diag([1 / s, 1 / s, 1.0]))
    b = cv2.warpAffine(src.astype(np.float32), Ws, size, flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderValue=-1.0)
    m = cv2.erode((b >= 0).astype(np.uint8), np.ones((erode, erode), np.uint8)) > 0
    x, y = _gradmag_of_input(go, size)[m], _gradmag(cv2.GaussianBlur(np.maximum(b, 0), (0, 0), 1.0))[m]
    if x.size < 100:
        return float("inf")
    x, y = x - x.mean(), y - y.mean()
    return float(1 - (x * y).sum() / max(1e-9, np.sqrt((x * x).sum() * (y * y).sum())))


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
