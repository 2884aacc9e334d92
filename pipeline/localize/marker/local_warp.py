"""The local-warp test: scene content the edit moved locally, seen as optical flow left after the
global registration where the original has texture and the pixels changed. The intensity test
misses such warps (every value stays within the original's local range)."""
from __future__ import annotations

import time

import cv2
import numpy as np

from ..registration import dis_flow
from .colour import max_channel
from .config import MarkerConfig
from .prepared import PreparedInput


def local_warp_flow(a: np.ndarray, edited_rgb: np.ndarray, preset: int) -> np.ndarray:
    """DIS flow (the preset's settings) from the input's analysis grey `a` to the edit's."""
    return dis_flow(preset).calc(a, cv2.cvtColor(edited_rgb, cv2.COLOR_RGB2GRAY), None)


def flow_input(normalised: np.ndarray, cov_s: np.ndarray | None, o_s: np.ndarray) -> np.ndarray:
    """What the flow sees of the edit: the colour-fitted edit, and the original where the edit shows no
    input - DIS fills the flow along a straight edge (unobservable there) from its neighbours, and
    black padding beside an edge made that 10-15 px."""
    return normalised if cov_s is None else cv2.copyTo(normalised, cov_s.astype(np.uint8), o_s.copy())


def differing(prep: PreparedInput, flow_edit: np.ndarray, cfg: MarkerConfig) -> np.ndarray:
    """Where the blurred edit differs from the blurred original by more than structure_diff_grey
    (uint8 0/255; |blur(e) - blur(o)| = |blur(e - o)|, in uint8)."""
    return cv2.compare(max_channel(cv2.absdiff(cv2.GaussianBlur(flow_edit, (0, 0), 1.0), prep.blurred_small())),
                       cfg.structure_diff_grey, cv2.CMP_GT)


def flow_early(prep: PreparedInput, differs: np.ndarray | None, cfg: MarkerConfig) -> bool:
    """Whether the flow will almost surely be needed, so worth starting beside the marker masks (on
    another core: ~5 ms less at 1280x720): half the least region's pixels differ before the test's
    5x5 dilation, as after a re-framing, zoom or rotation (the double resampling changes pixels
    along edges; the sample's clean edit and square crop: ~0.25 of it, 3:2 0.8, pad 4)."""
    if differs is None or not cfg.early_flow:
        return False
    aw, ah = prep.analysis_size
    return cv2.countNonZero(differs) >= 0.5 * cfg.region_min_frac * aw * ah


def structure_changed(prep: PreparedInput, edited: np.ndarray, dot_zone: np.ndarray, border_px: int,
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
        flow = local_warp_flow(prep.grey_small(), edited, cfg.structure_preset)
    fast = (flow[..., 0] ** 2 + flow[..., 1] ** 2) > cfg.structure_min ** 2
    moved = (fast & (prep.textured(cfg.structure_texture) > 0) & (differs > 0) & (keep > 0)).astype(np.uint8)
    return cv2.morphologyEx(moved, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8)) > 0
