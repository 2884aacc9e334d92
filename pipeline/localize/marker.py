"""Find the neon-green placement dot that an image-editing model added, and judge the edit.

Steps: (1) map the edited image onto the input pixel grid (registration.py: per-axis resize + an
affine ECC for the few-pixel shift/zoom editors introduce; keypoints + RANSAC similarity + ECC when
the edit was re-framed - cropped, padded, zoomed, rotated); input pixels the edit does not show are
masked out of every later test, and a dot the model drew where the edit shows no input (padding,
an out-painted margin) is `marker_out_of_view`; (2) normalise global
colour/lighting with a per-channel gain/offset fit; (3) a pixel is a marker candidate when it is
neon green *and* became greener than the original there (so green things already in the scene are
never taken for the marker); (4) connected components -> plausible dots, minus green objects of
the original that the edit merely moved; (5) what changed outside the dots - pixels beyond the
original's local range, and local warps seen as residual optical flow - decides scene_distorted /
object_hallucinated (a dominant region of colours the scene does not have nearby).

The outcome uses the shared status vocabulary; the evidence (masks, blobs, change map, warp) is
returned so the console can show why.
"""
from __future__ import annotations

import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from typing import Any

import cv2
import numpy as np

from ..errors import InputError, Status
from .registration import (Grey, Registration, RegistrationConfig, apply_warp, coverage_mask,  # noqa: F401
                           map_to_input_grid, prepare_grey, register_affine, register_edit, shrink)


@dataclass(frozen=True)
class MarkerConfig:
    # neon green in OpenCV HSV (H 0..180): pure (0,255,0) is H=60; (57,255,20) ~ H=53
    hue_range: tuple[int, int] = (35, 88)
    min_saturation: int = 90
    min_value: int = 80
    min_green_gain: int = 45      # (G - max(R, B)) must grow by this much vs the original
    min_green_gain_local: int | None = 15  # a dot needs min_beyond_px pixels greener by this than the original's
    min_beyond_px: int = 3                 # greenest pixel within 1 px (None: no such test); see _green_change
    faint_green_gain: int = 30
    faint_min_area_frac: float = 4e-5   # a faint mark's least area (~12 px at 640x480; the simulated faint dot is ~38)
    min_dot_area_frac: float = 8e-6     # of the image area (~2.5 px at 640x480, ~7 px at 1280x720)
    max_dot_area_frac: float = 0.012    # a "small dot" larger than this is no dot
    min_fill: float = 0.35              # area / bbox area; a disk is 0.785
    max_elongation: float = 3.5
    merge_radius_frac: float = 0.012    # blobs closer than this (x image diagonal) are one dot
    ambiguous_ratio: float = 0.2        # 2nd dot score >= ratio * best -> ambiguous
    change_threshold: int = 40          # per-channel difference beyond the local 3x3 range
    distorted_frac: float = 0.06        # changed pixels outside the dot, fraction of the image
    region_min_frac: float = 0.002      # a changed region this big (of the image) is an alteration
    region_group_px: int = 6            # changed pixels this close (analysis px) form one region
    novel_colour_frac: float = 0.2      # share of a region's colours absent nearby -> new object (warps: < 0.07)
    new_object_share: float = 0.5       # ...when such regions hold this share of all changed regions' area
    moved_green_frac: float = 0.3       # original green lost next to a candidate (of its area) -> a moved object
    structure_check: bool = True        # residual optical flow catches warps the intensity test misses
    structure_min: float = 1.5          # residual flow (analysis px, image <= 640 px wide) counted as a local warp
    structure_min_reframed: float = 2.0 # ...after a re-framing (resampled twice: edges ring and shift by ~1 px more;
                                        # 2.5 while the registration left up to 3 px at the far corners)
    structure_texture: float = 12.0     # ...where the original's grey gradient exceeds this
    structure_diff_grey: float = 6.0    # ...and where the pixels themselves differ by more than this
    early_flow: bool = True             # the local-warp flow on a second thread beside the marker masks when it
                                        # will almost surely run (same result; see detect_marker)
    structure_preset: int = cv2.DISOPTICAL_FLOW_PRESET_FAST  # MEDIUM: as good on the editsim set, 3x slower
    register: bool = True
    max_register_px: int = 320          # ECC works on a copy at most this wide
    registration: RegistrationConfig = RegistrationConfig()
    out_of_view_margin_frac: float = 0.004  # a dot this close (x diagonal) to what the edit does not show is cut off


@dataclass
class MarkerDetection:
    status: Status
    pixel: tuple[float, float] | None
    message: str
    blobs: list[dict[str, Any]] = field(default_factory=list)
    changed_frac: float = 0.0
    regions: list[dict[str, Any]] = field(default_factory=list)
    warp: np.ndarray | None = None          # 2x3, input grid -> resized edited grid
    registered: np.ndarray | None = None    # edited image on the input grid
    marker_mask: np.ndarray | None = None
    change_mask: np.ndarray | None = None
    timings_ms: dict[str, float] = field(default_factory=dict)
    registration: Registration | None = None
    covered_mask: np.ndarray | None = None  # input pixels the edit shows (bool, input grid)
    margin_blobs: list[dict[str, Any]] = field(default_factory=list)  # dots where the edit shows no input (input-grid px)

    def summary(self) -> dict[str, Any]:
        reg = self.registration
        return {"status": str(self.status), "pixel": None if self.pixel is None else [round(self.pixel[0], 2), round(self.pixel[1], 2)],
                "message": self.message, "blobs": self.blobs, "changed_frac": round(self.changed_frac, 5),
                "regions": self.regions, "warp": None if self.warp is None else np.round(self.warp, 5).tolist(),
                "registration": None if reg is None else reg.summary(),
                "registration_kind": None if reg is None else reg.kind,
                "registration_residual": None if reg is None or not np.isfinite(reg.residual) else round(float(reg.residual), 4),
                "coverage": None if reg is None else round(float(reg.coverage), 4),
                "margin_blobs": self.margin_blobs}


class PreparedInput:
    """The input image and what marker detection derives from it alone: its grey copies, keypoints,
    corners and gradients (registration), its analysis-size copy, local range, blur and texture mask
    (the change tests). Each is made once, on demand; `prepare_input` makes them all at once, so a
    caller can do it while the model call is in flight (~11 ms at 1280x720 then off the time from
    the answer to the marker). Detection is the same with a prepared input or a bare image. Plain
    arrays and dicts: it pickles into a worker process."""

    def __init__(self, rgb: np.ndarray):
        self.rgb = _check_image(rgb, "original image")
        self.grey = Grey(self.rgb)
        self._memo: dict[tuple, Any] = {}
        h, w = self.rgb.shape[:2]
        s = min(1.0, 640.0 / w)       # the analysis size: <= 640 px wide (coarse decisions)
        self.analysis_scale = s
        self.analysis_size = (max(16, int(round(w * s))), max(16, int(round(h * s))))

    @property
    def shape(self) -> tuple[int, ...]:
        return self.rgb.shape

    # What crosses to a worker process: the image and what is costly to make. The large copies that
    # are quick to make again (the full grey, its G channel, the analysis copy, its range and blur:
    # ~2.5 ms at 1280x720) stay behind - 8.8 -> 4.0 MB, and ~14 -> ~5 ms to send to a worker here.
    _CARRIED = ("textured",)

    def __getstate__(self) -> dict:
        st = self.__dict__.copy()
        st["_memo"] = {k: v for k, v in self._memo.items() if k[0] in self._CARRIED}
        st["grey"] = (self.grey._at, self.grey.memo)
        return st

    def __setstate__(self, st: dict) -> None:
        at, memo = st.pop("grey")
        self.__dict__.update(st)
        self.grey = Grey(self.rgb)
        self.grey._at, self.grey.memo = at, memo

    def _get(self, key: tuple, make):
        if key not in self._memo:
            self._memo[key] = make()
        return self._memo[key]

    def small(self, im: np.ndarray) -> np.ndarray:
        """An input-grid image at the analysis size."""
        return cv2.resize(im, self.analysis_size, interpolation=cv2.INTER_AREA) if self.analysis_scale < 1.0 else im

    def rgb_small(self) -> np.ndarray:
        return self._get(("rgb_small",), lambda: self.small(self.rgb))

    def green(self) -> np.ndarray:
        """The input's G channel (full size)."""
        return self._get(("green",), lambda: cv2.extractChannel(self.rgb, 1))

    def local_range(self) -> tuple[np.ndarray, np.ndarray]:
        """(3x3 minimum, 3x3 maximum) of the analysis copy, per channel."""
        k3 = np.ones((3, 3), np.uint8)
        return self._get(("range3",), lambda: (cv2.erode(self.rgb_small(), k3), cv2.dilate(self.rgb_small(), k3)))

    def blurred_small(self) -> np.ndarray:
        return self._get(("blur1",), lambda: cv2.GaussianBlur(self.rgb_small(), (0, 0), 1.0))

    def grey_small(self) -> np.ndarray:
        return self._get(("grey_small",), lambda: cv2.cvtColor(self.rgb_small(), cv2.COLOR_RGB2GRAY))

    def textured(self, texture: float) -> np.ndarray:
        """Where the analysis copy's blurred grey gradient exceeds `texture`, dilated by 2 px (uint8 0/1)."""
        def make():
            af = cv2.GaussianBlur(self.grey_small(), (0, 0), 1.0)
            grad2 = cv2.Sobel(af, cv2.CV_32F, 1, 0, ksize=3) ** 2 + cv2.Sobel(af, cv2.CV_32F, 0, 1, ksize=3) ** 2
            return cv2.dilate((grad2 > texture ** 2).astype(np.uint8), np.ones((5, 5), np.uint8))
        return self._get(("textured", float(texture)), make)


def prepare_input(original_rgb: np.ndarray | PreparedInput, cfg: "MarkerConfig | None" = None) -> PreparedInput:
    """Everything detect_marker derives from the input alone, made now (see PreparedInput)."""
    cfg = cfg or MarkerConfig()
    prep = original_rgb if isinstance(original_rgb, PreparedInput) else PreparedInput(original_rgb)
    if cfg.register:
        prepare_grey(prep.grey, _registration_config(cfg))
    prep.local_range()
    prep.green()
    if cfg.structure_check:
        prep.blurred_small()
        prep.textured(cfg.structure_texture)
    return prep


def _registration_config(cfg: "MarkerConfig") -> RegistrationConfig:
    rcfg = cfg.registration
    if not cfg.register or cfg.max_register_px != rcfg.max_px:
        rcfg = replace(rcfg, ecc=cfg.register, max_px=cfg.max_register_px)
    return rcfg


def _check_image(img, name: str) -> np.ndarray:
    if not isinstance(img, np.ndarray) or img.ndim != 3 or img.shape[2] not in (3, 4):
        raise InputError(name, f"must be an HxWx3 RGB image, got shape {getattr(img, 'shape', None)}")
    if img.dtype != np.uint8:
        raise InputError(name, f"must be uint8, got {img.dtype}")
    if min(img.shape[:2]) < 16:
        raise InputError(name, f"is too small ({img.shape[1]}x{img.shape[0]})")
    return img[..., :3]


def _warp_reach_px(warp: np.ndarray | None, w: int, h: int) -> float:
    """How far the registration moves the image corners (px): the band it fills from outside."""
    if warp is None:
        return 0.0
    corners = np.array([[0, 0, 1], [w - 1, 0, 1], [0, h - 1, 1], [w - 1, h - 1, 1]], float)
    return float(np.abs(corners @ warp.T - corners[:, :2]).max())


def _fit_colour(original: np.ndarray, edited: np.ndarray, exclude: np.ndarray) -> np.ndarray:
    """Per-channel gain/offset (3x4, for cv2.transform) mapping edited -> original colours (a global
    lighting/colour shift), robust to the edited regions."""
    keep = ~exclude
    step = max(1, int(np.sqrt(keep.size / 12000)))
    sel = keep[::step, ::step]
    xs = edited[::step, ::step][sel].astype(np.float32)    # (n, 3)
    ys = original[::step, ::step][sel].astype(np.float32)
    M = np.zeros((3, 4), np.float32)
    for c in range(3):
        x, y = xs[:, c], ys[:, c]
        gain, off = 1.0, 0.0
        for _ in range(2):  # refit once without the worst residuals (the edited regions)
            if len(x) < 10:
                break
            vx = float(x.var())
            gain = float(((x - x.mean()) * (y - y.mean())).mean() / vx) if vx > 1e-6 else 1.0
            off = float(y.mean() - gain * x.mean())
            r = np.abs(gain * x + off - y)
            k = int(0.8 * (len(r) - 1))  # the 80th percentile; partition is ~20x quicker than np.percentile
            m = r < max(8.0, float(np.partition(r, k)[k]))
            x, y = x[m], y[m]
        if not (0.3 < gain < 3.0):
            gain, off = 1.0, 0.0
        M[c, c], M[c, 3] = gain, off
    return M


def _max_channel(x: np.ndarray) -> np.ndarray:
    """Per-pixel max over the 3 channels (numpy's .max(axis=2) is ~10x slower on HxWx3)."""
    return np.maximum(np.maximum(x[..., 0], x[..., 1]), x[..., 2])


def _greenness(img: np.ndarray) -> np.ndarray:
    i = img.astype(np.int16, copy=False)
    return i[..., 1] - np.maximum(i[..., 0], i[..., 2])


def _green_change(prep: PreparedInput, registered: np.ndarray, colour_M: np.ndarray, registered_n: np.ndarray | None,
                  neon_e: np.ndarray, covered: np.ndarray | None,
                  cfg: MarkerConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(gain, strong, faint, beyond): how much greener each pixel became (int16: G - max(R, B) of the
    colour-fitted edit minus the original's), the strong marker mask (neon and greener by
    min_green_gain) and the faint one (G rose by faint_green_gain, more than R and B did, and the
    pixel became greener by as much), uint8 0/255, both zero where the edit shows no input; and the
    strong pixels that are also greener than the original's 3x3 around them (uint8 0/1: a dot
    needs some, see _blobs; None when cfg.min_green_gain_local is None).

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
    g_e = _greenness(rn)
    g = g_e - _greenness(on)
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
            beyond[i_st] = (g_e[st] - _local_max_greenness(original, i_st)) >= cfg.min_green_gain_local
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


def _local_max_greenness(original: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """The original's greenness (int16), max over the 3x3 around each flat index in `idx`, edge
    pixels replicated - gathered at those pixels only (they are the few strong marker pixels)."""
    H, W = original.shape[:2]
    ys, xs = np.divmod(idx, W)
    flat = original.reshape(-1, 3)
    best = None
    for dy in (-1, 0, 1):
        yy = np.clip(ys + dy, 0, H - 1) * W
        for dx in (-1, 0, 1):
            g = _greenness(flat[yy + np.clip(xs + dx, 0, W - 1)])
            best = g if best is None else np.maximum(best, g)
    return best


def _close3(mask: np.ndarray) -> np.ndarray:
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


def _blobs(mask: np.ndarray, gain: np.ndarray, cfg: MarkerConfig, area_total: int,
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


def _neon(hsv: np.ndarray, cfg: MarkerConfig) -> np.ndarray:
    """uint8 mask of the marker's colour (the HSV box of the config)."""
    return cv2.inRange(hsv, (cfg.hue_range[0], cfg.min_saturation, cfg.min_value), (cfg.hue_range[1], 255, 255))


def _drop_moved_green(dots: list[dict], original: np.ndarray, neon_edited: np.ndarray,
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
        green_o = _neon(cv2.cvtColor(original[Y0:Y1, X0:X1], cv2.COLOR_RGB2HSV), cfg) > 0
        lost = green_o & ~neon_edited[Y0:Y1, X0:X1]
        n_lost = 0
        if lost.any():
            lost = cv2.morphologyEx(lost.astype(np.uint8), cv2.MORPH_OPEN, k3)  # not edge noise
            n_lost = int(np.count_nonzero(lost[y0 - Y0:y1 - Y0, x0 - X0:x1 - X0]))
        if n_lost < cfg.moved_green_frac * b["area_px"]:
            keep.append(b)
    return keep


def _merge_close(dots: list[dict], radius_px: float) -> list[dict]:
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


def detect_marker(original_rgb: np.ndarray | PreparedInput, edited_rgb: np.ndarray,
                  cfg: MarkerConfig = MarkerConfig()) -> MarkerDetection:
    """Locate the dot on the original's pixel grid and classify the edit (see module doc). The
    original may be given prepared (`prepare_input`, e.g. while the model call was in flight)."""
    t0 = time.perf_counter()
    prep = original_rgb if isinstance(original_rgb, PreparedInput) else PreparedInput(original_rgb)
    original = prep.rgb
    edited = _check_image(edited_rgb, "edited image")
    h, w = original.shape[:2]
    area_total = h * w
    timings: dict[str, float] = {}

    resized, reg = register_edit(prep.grey, edited, _registration_config(cfg))
    warp = reg.warp
    registered = apply_warp(resized, warp, reframed=reg.reframed, edited=edited, size=(w, h))
    # what the edit shows of the input: the part the warp maps onto the edit (on the fast path all
    # but a band that replicated edge pixels fill; a zoom of 10 % makes that band ~60 px wide)
    covered = coverage_mask(warp, w, h) if reg.reframed or _warp_reach_px(warp, w, h) > 1.0 else None
    # dots where the edit shows no input: the raw edit only, so on the second thread meanwhile
    margin_f = (_side_thread().submit(_margin_dots, edited, warp, w, h, cfg, area_total)
                if reg.reframed and reg.coverage is not None else None)
    t1 = time.perf_counter()
    timings["register"] = (t1 - t0) * 1e3

    # Global colour/lighting first (analysis size, <= 640 px wide; the edit's neon pixels and what it
    # does not show left out of the fit): "became greener" is then judged against the original's
    # colours, so a green-tinted colour shift does not turn yellow or lime things into markers.
    s = prep.analysis_scale
    aw, ah = prep.analysis_size
    small = prep.small
    o_s, r_s = prep.rgb_small(), small(registered)
    hsv = cv2.cvtColor(registered, cv2.COLOR_RGB2HSV)
    neon_e = _neon(hsv, cfg)
    cov_s = cov_any = None
    if covered is not None:
        # not shown by the edit: neither "changed" nor "marker"; eroded for the edge's interpolation.
        # (On the fast path the intensity test keeps its border band; the flow test, whose patches
        # reach past it into replicated rows, uses this too.)
        cov_any = cv2.erode(small(covered.astype(np.uint8) * 255), np.ones((9, 9), np.uint8)) > 127
        cov_s = cov_any if reg.reframed else None
    excl = cv2.dilate(small(neon_e), np.ones((5, 5), np.uint8)) > 0
    colour_M = _fit_colour(o_s, r_s, excl if cov_s is None else excl | ~cov_s)
    normalised = cv2.transform(r_s, colour_M)  # saturates to uint8
    # the flow sees the original where the edit shows no input: DIS fills the flow along a straight edge
    # (unobservable there) from its neighbours, and black padding beside an edge made that 10-15 px
    flow_edit = normalised if cov_s is None else cv2.copyTo(normalised, cov_s.astype(np.uint8), o_s.copy())
    # The local-warp test's flow runs beside the marker masks (on another core: ~5 ms less at 1280x720)
    # when it will almost surely be needed: half the least region's pixels differ before the test's
    # 5x5 dilation, as after a re-framing, zoom or rotation (the double resampling changes pixels along
    # edges; the sample's clean edit and square crop: ~0.25 of it, 3:2 0.8, pad 4); else as before
    # (|blur(e) - blur(o)| = |blur(e - o)|, in uint8)
    differs = (cv2.compare(_max_channel(cv2.absdiff(cv2.GaussianBlur(flow_edit, (0, 0), 1.0), prep.blurred_small())),
                           cfg.structure_diff_grey, cv2.CMP_GT) if cfg.structure_check else None)
    flow = (_side_thread().submit(_dis_flow, prep.grey_small(), flow_edit, cfg.structure_preset)
            if differs is not None and cfg.early_flow and cv2.countNonZero(differs) >= 0.5 * cfg.region_min_frac * aw * ah
            else None)
    gain, strong, faint, beyond = _green_change(prep, registered, colour_M, normalised if r_s is registered else None,
                                                neon_e, covered, cfg)
    k3 = np.ones((3, 3), np.uint8)
    strong, faint = _close3(strong), _close3(faint)

    dots, big_green = _blobs(strong, gain, cfg, area_total, beyond)
    dots = _drop_moved_green(dots, original, neon_e > 0, cfg)
    diag = float(np.hypot(w, h))
    dots = _merge_close(dots, cfg.merge_radius_frac * diag)
    t2 = time.perf_counter()
    timings["threshold"] = (t2 - t1) * 1e3

    # --- what changed outside the dot(s), judged at <= 640 px wide (coarse decisions) --------
    faint_s = small(faint.astype(np.uint8)) > 0
    lo, hi = prep.local_range()
    e = cv2.GaussianBlur(normalised, (3, 3), 0)
    # how far each channel lies outside the original's local range, in uint8: cv2.subtract saturates a
    # channel inside the range to 0, which the threshold reads as the int16 difference's negative
    excess = _max_channel(cv2.max(cv2.subtract(lo, e), cv2.subtract(e, hi)))
    changed = excess > cfg.change_threshold
    # The dots (and a margin for their halo/JPEG ringing) are the intended change.
    dot_zone = np.zeros((ah, aw), np.uint8)
    for b in dots:
        r = int((np.sqrt(b["area_px"] / np.pi) * 2.5 + 0.006 * diag) * s)
        cv2.circle(dot_zone, (int(round(b["pixel"][0] * s)), int(round(b["pixel"][1] * s))), r, 1, -1)
    dot_zone = dot_zone > 0
    dot_zone |= faint_s & (cv2.dilate(dot_zone.astype(np.uint8), np.ones((9, 9), np.uint8)) > 0)
    changed &= ~dot_zone
    # Near the border a shift/zoom brings in content the original never showed: not an edit.
    # (on a re-framing the coverage mask already excludes what the edit does not show)
    border = int(np.ceil((0.0 if reg.reframed else _warp_reach_px(warp, w, h)) * s)) + 2 + int(0.01 * max(aw, ah))
    changed[:border, :] = changed[-border:, :] = False
    changed[:, :border] = changed[:, -border:] = False
    if cov_s is not None:
        changed &= cov_s
    changed = cv2.morphologyEx(changed.astype(np.uint8), cv2.MORPH_OPEN, k3) > 0
    scfg = cfg if not reg.reframed else replace(cfg, structure_min=cfg.structure_min_reframed)
    moved = (_structure_changed(prep, flow_edit, dot_zone if cov_any is None else dot_zone | ~cov_any, border, scfg,
                                cfg.region_min_frac * aw * ah, differs, flow, timings)
             if cfg.structure_check else np.zeros_like(changed))
    changed |= moved
    # share of what the edit shows (a crop that shows half the input must not halve the figure)
    changed_frac = float(changed.mean()) if cov_s is None else float(changed.sum() / max(1, cov_s.sum()))
    regions = _changed_regions(changed, moved, o_s, r_s, cfg, aw * ah)
    for r in regions:  # report in input pixels
        r["bbox"] = [int(round(v / s)) for v in r["bbox"]]
        r["centroid"] = [round(v / s, 1) for v in r["centroid"]]
        r["area_px"] = int(round(r["area_px"] / (s * s)))
    t3 = time.perf_counter()
    timings["change"] = (t3 - t2) * 1e3

    margin = margin_f.result() if margin_f is not None else []
    best = dots[0] if dots else None
    det = MarkerDetection(status=Status.OK, pixel=None, message="", blobs=[_pub(b) for b in dots],
                          changed_frac=changed_frac, regions=regions, warp=warp, registered=registered,
                          marker_mask=strong, change_mask=changed, timings_ms=timings, registration=reg,
                          covered_mask=covered, margin_blobs=margin)
    suggestion = tuple(best["pixel"]) if best else None
    cut = best is not None and covered is not None and _near_uncovered(best, covered, cfg.out_of_view_margin_frac * diag)
    framing = (f" (the edit was re-framed: registered by {reg.kind}, residual {reg.residual:.3f}, "
               f"showing {reg.coverage:.0%} of the input)") if reg.reframed else ""

    # a dot in the margin beside a speck on the scene (a few px of JPEG/WebP green on a green
    # edge) is the model's marker in the margin: the speck is no marker of comparable weight
    margin_wins = bool(margin and dots) and dots[0]["area_px"] < cfg.ambiguous_ratio * max(
        m["area_px"] for m in margin) / max(1e-9, abs(float(np.linalg.det(np.diag([edited.shape[1] / w, edited.shape[0] / h])
                                                                         @ warp[:, :2]))))
    if (margin and not dots) or margin_wins or cut:
        det.status, det.pixel = Status.MARKER_OUT_OF_VIEW, None
        where = (f"at ({margin[0]['pixel'][0]:.0f}, {margin[0]['pixel'][1]:.0f}) on the input grid, outside the part of "
                 "the scene the edit shows" if not cut else
                 f"at ({best['pixel'][0]:.0f}, {best['pixel'][1]:.0f}), cut off by the edge of what the edit shows")
        det.message = (f"the model cropped or padded the view and drew its marker {where}{framing}; that point has no "
                       "depth to ground it - retry asking for the input's framing and aspect ratio, or click the point")
    elif changed_frac > cfg.distorted_frac:
        det.status, det.pixel = Status.SCENE_DISTORTED, suggestion
        det.message = (f"the edit changed {changed_frac:.0%} of the scene outside the marker{framing}; the model did not "
                       "keep the scene unchanged, so its marker cannot be trusted - retry or click the point")
    elif big_green or (regions and sum(r["area_px"] for r in regions if r["kind"] == "new_object")
                       >= cfg.new_object_share * sum(r["area_px"] for r in regions)):
        # a new object is one dominant blob of new colours; novel colours scattered among many
        # altered regions are a re-rendered scene (blur and shifts blend colours too)
        det.status, det.pixel = Status.OBJECT_HALLUCINATED, suggestion
        det.message = ("the edit added an object to the scene besides the marker; retry the model or click the point")
    elif regions:
        det.status, det.pixel = Status.SCENE_DISTORTED, suggestion
        det.message = ("the edit altered part of the scene besides adding the marker; retry or click the point")
    elif len(dots) >= 2 and dots[1]["score"] >= cfg.ambiguous_ratio * dots[0]["score"]:
        det.status, det.pixel = Status.AMBIGUOUS_MARKER, None
        det.message = (f"the edit has {len(dots)} plausible markers, at "
                       + ", ".join(f"({b['pixel'][0]:.0f}, {b['pixel'][1]:.0f})" for b in dots[:4])
                       + "; pick one by clicking, or retry")
    elif best is not None:
        det.status, det.pixel = Status.OK, suggestion
        det.message = f"marker at ({best['pixel'][0]:.1f}, {best['pixel'][1]:.1f}){framing}"
    else:
        # a faint mark must be dot-sized: 3-px specks of interpolation/JPEG ringing at an edge are not
        fdots, _ = _blobs(faint, gain, cfg, area_total)
        fdots = [b for b in fdots if b["area_px"] >= cfg.faint_min_area_frac * area_total]
        fdots = _merge_close(fdots, cfg.merge_radius_frac * diag)
        if fdots:
            det.status, det.pixel = Status.FAINT_MARKER, tuple(fdots[0]["pixel"])
            det.blobs = [_pub(b) for b in fdots]
            det.message = (f"only a faint green mark at ({fdots[0]['pixel'][0]:.0f}, {fdots[0]['pixel'][1]:.0f}); "
                           "confirm it or click the point")
        else:
            det.status = Status.NO_MARKER
            det.message = "no neon-green marker found in the edited image; retry the model or click the point"
    det.timings_ms["total"] = (time.perf_counter() - t0) * 1e3
    return det


def _near_uncovered(b: dict, covered: np.ndarray, margin_px: float) -> bool:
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


def _margin_dots(edited: np.ndarray, warp: np.ndarray, w: int, h: int, cfg: MarkerConfig, area_total: int) -> list[dict]:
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
    neon = (_neon(cv2.cvtColor(e, cv2.COLOR_RGB2HSV), cfg) > 0) & outside
    if not neon.any():
        return []
    # blob sizes judged as fractions of the edit's own area at this size
    dots, _ = _blobs(neon, np.full(neon.shape, 100, np.int16), cfg, sz[0] * sz[1])
    Gi = cv2.invertAffineTransform(G)
    out = []
    for b in dots:
        x, y = Gi @ np.array([b["pixel"][0], b["pixel"][1], 1.0])
        out.append({"pixel": [round(float(x), 1), round(float(y), 1)], "edit_pixel": [round(b["pixel"][0] / s, 1), round(b["pixel"][1] / s, 1)],
                    "area_px": int(round(b["area_px"] / (s * s)))})
    return out


def _pub(b: dict) -> dict:
    return {"pixel": [round(b["pixel"][0], 2), round(b["pixel"][1], 2)], "area_px": int(b["area_px"]),
            "score": round(float(b.get("score", 0.0)), 1)}


_SIDE_THREAD: dict[int, ThreadPoolExecutor] = {}


def _side_thread() -> ThreadPoolExecutor:
    """One thread per process for the work detect_marker does beside its main line (the margin dots,
    the early local-warp flow); a forked child gets its own: the parent's thread does not exist there."""
    pid = os.getpid()
    if pid not in _SIDE_THREAD:
        _SIDE_THREAD.clear()
        _SIDE_THREAD[pid] = ThreadPoolExecutor(1, thread_name_prefix="marker-side")
    return _SIDE_THREAD[pid]


def _dis_flow(a: np.ndarray, edited_rgb: np.ndarray, preset: int) -> np.ndarray:
    return cv2.DISOpticalFlow_create(preset).calc(a, cv2.cvtColor(edited_rgb, cv2.COLOR_RGB2GRAY), None)


def _structure_changed(prep: PreparedInput, edited: np.ndarray, dot_zone: np.ndarray, border_px: int,
                       cfg: MarkerConfig, min_area_px: float, differs_raw: np.ndarray, flow=None,
                       timings: dict[str, float] | None = None) -> np.ndarray:
    """Where the edit moved scene content locally (a warp), at the analysis size. `differs_raw`:
    where the blurred edit differs from the blurred original by more than structure_diff_grey
    (uint8 0/255); `flow`: the DIS flow's future when it was started early.

    A smooth warp keeps every intensity within the local range of the original (so the intensity
    test misses it, above all on low-contrast or periodic texture) but shifts edges by pixels; the
    dense optical flow left after global registration measures that. DIS flow (~7 ms at 640x480;
    Farneback took 60-100 ms) at the full analysis size: coarser loses fine texture (stripes alias
    away). Motion counts only where the original has texture (flow is undefined on flat regions,
    and a warp there changes nothing) and where the pixels did change (on repeated or weak
    texture flow finds motion where the edit left the pixels as they were)."""
    h, w = edited.shape[:2]   # the analysis size
    none = np.zeros((h, w), bool)
    win = 8  # DIS patch size: flow within a patch or two of the border is extrapolated
    keep = np.zeros((h, w), np.uint8)
    m = max(win, border_px)
    keep[m:h - m, m:w - m] = 1
    keep[cv2.dilate(dot_zone.astype(np.uint8), np.ones((4 * win + 1, 4 * win + 1), np.uint8)) > 0] = 0
    differs = cv2.dilate(((differs_raw > 0) & (keep > 0)).astype(np.uint8), np.ones((5, 5), np.uint8))
    if int(np.count_nonzero(differs)) < min_area_px:
        return none  # too little changed for any region to count: skip the flow
    if flow is not None:   # started beside the marker masks: what is left of it to wait for is evidence
        t0 = time.perf_counter()
        flow = flow.result()
        if timings is not None:
            timings["flow_wait"] = (time.perf_counter() - t0) * 1e3
    else:
        flow = _dis_flow(prep.grey_small(), edited, cfg.structure_preset)
    fast = (flow[..., 0] ** 2 + flow[..., 1] ** 2) > cfg.structure_min ** 2
    moved = (fast & (prep.textured(cfg.structure_texture) > 0) & (differs > 0) & (keep > 0)).astype(np.uint8)
    return cv2.morphologyEx(moved, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8)) > 0


def _changed_regions(changed: np.ndarray, moved: np.ndarray, original: np.ndarray, edited: np.ndarray,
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
