"""`segment_tabletop`: the five steps in order (see the package's docstring), and the backend class."""
from __future__ import annotations

import asyncio
import time
from typing import Any, ClassVar

import cv2
import numpy as np

from ...errors import Status
from ...geometry import RGBDFrame
from ..base import SegmentationResult, SegmentPrompt, failure
from .clusters import Selection, _nearest_valid, select_clusters
from .config import TabletopConfig
from .grabcut import _box_mask, _fill, _refine
from .grid import WorkGrid, height_image, work_grid
from .plane import _min_height
from .refusal import Refusal
from .support import support_plane

NAME = "tabletop"


class TabletopSegmenter:
    name: ClassVar[str] = NAME

    def __init__(self, **config: Any):
        from ...registry import validate_options
        self.config = TabletopConfig(**validate_options("segmenter", NAME, config))

    async def segment(self, frame: RGBDFrame, prompt: SegmentPrompt) -> SegmentationResult:
        # ~0.1 s of CPU: off the event loop so an API serving other requests stays responsive
        return await asyncio.to_thread(segment_tabletop, frame, prompt, self.config)


def segment_tabletop(frame: RGBDFrame, prompt: SegmentPrompt, cfg: TabletopConfig = TabletopConfig()) -> SegmentationResult:
    try:
        return _segment(frame, prompt, cfg)
    except Refusal as r:
        return failure(NAME, r.status, r.message, **r.evidence)


def _segment(frame: RGBDFrame, prompt: SegmentPrompt, cfg: TabletopConfig) -> SegmentationResult:
    t0 = time.perf_counter()
    box_px = _check_prompt(frame, prompt)
    g = work_grid(frame, prompt, box_px, cfg)
    refs = _reference_pixels(g, prompt, cfg)
    t1 = time.perf_counter()
    support = support_plane(frame, g, refs, cfg)
    plane = support.plane
    min_h = _min_height(plane, cfg)
    height_img_m = height_image(g, plane)
    above = g.valid & (height_img_m > min_h) & (height_img_m < cfg.max_height_m)
    t2 = time.perf_counter()
    sel = select_clusters(g, above, prompt, refs, plane, cfg)
    t3 = time.perf_counter()
    mask, geo, height_img_m = _refined_mask(frame, g, sel, height_img_m, min_h, refs, box_px, cfg)
    t4 = time.perf_counter()
    score = float((mask & geo).sum() / max(1, (mask | geo).sum()))
    best_h = support.prompt_height_m
    ev = {"plane_cam": [round(float(x), 5) for x in plane.n] + [round(float(plane.d), 5)],
          "plane_sigma_mm": round(plane.sigma_m * 1000, 2), "min_height_mm": round(min_h * 1000, 2),
          "prompt_height_mm": round(best_h * 1000, 1), "n_planes": support.n_planes,
          "gravity_prior": support.gravity_prior, "clusters": int(sel.n_labels - 1),
          "selected": sorted(int(s) for s in sel.selected), "geometric_area_px": int(geo.sum()),
          "geometric_mask": geo, "height_m": height_img_m}
    return SegmentationResult(mask=mask, status=Status.OK, backend=NAME,
                              message=f"object segmented: {int(mask.sum())} px, {best_h * 100:.1f} cm above the support",
                              score=score, evidence=ev,
                              timings_ms={"prompt": (t1 - t0) * 1e3, "plane": (t2 - t1) * 1e3, "clusters": (t3 - t2) * 1e3,
                                          "refine": (t4 - t3) * 1e3, "total": (t4 - t0) * 1e3})


def _check_prompt(frame: RGBDFrame, prompt: SegmentPrompt) -> tuple[int, int, int, int] | None:
    """Refuses a prompt geometry cannot use; returns its box clipped to the frame (or None)."""
    H, W = frame.height, frame.width
    if not prompt.points and prompt.box is None:
        raise Refusal(Status.BAD_PROMPT,
                      f"tabletop segments by geometry and cannot find an object by its name ({prompt.text!r}); "
                      "click on the object or drag a box around it, or use a backend that understands names: "
                      "sam-http (scripts/serve_sam.py, SAM 3) or sam (pip install -e '.[gpu]')")
    for (u, v) in prompt.points:
        if not (0 <= u <= W - 1 and 0 <= v <= H - 1):
            raise Refusal(Status.BAD_PROMPT, f"the click at ({u:g}, {v:g}) lies outside the {W}x{H} image; "
                          "click on the object inside the picture")
    if prompt.box is None:
        return None
    x0, y0, x1, y1 = prompt.box
    bx0, by0 = max(0, int(np.floor(x0))), max(0, int(np.floor(y0)))
    bx1, by1 = min(W, int(np.ceil(x1))), min(H, int(np.ceil(y1)))
    if bx1 - bx0 < 3 or by1 - by0 < 3:
        raise Refusal(Status.BAD_PROMPT, f"the box ({x0:g},{y0:g})-({x1:g},{y1:g}) has no area inside the "
                      f"{W}x{H} image; drag a box around the object")
    return (bx0, by0, bx1, by1)


def _reference_pixels(g: WorkGrid, prompt: SegmentPrompt, cfg: TabletopConfig) -> list[tuple[int, int]]:
    """The grid pixel with depth nearest each click."""
    refs: list[tuple[int, int]] = []
    for (u, v), (uw, vw) in zip(prompt.points, g.points):
        px = _nearest_valid(g.valid, int(round(uw)), int(round(vw)), cfg.search_px)
        if px is None:
            raise Refusal(Status.NO_DEPTH, f"the click at ({u:g}, {v:g}) has no depth reading within "
                          f"{cfg.search_px} px (a hole: dark, shiny or too near/far); click on a part of the object "
                          "the depth camera sees, or drag a box around it")
        refs.append(px)
    box = g.box
    if box is not None and not refs and g.valid[box[1]:box[3], box[0]:box[2]].sum() < cfg.min_cluster_px:
        raise Refusal(Status.NO_DEPTH, "the box holds almost no depth readings; drag it around an object "
                      "the depth camera sees")
    return refs


def _refined_mask(frame: RGBDFrame, g: WorkGrid, sel: Selection, height_img_m: np.ndarray, min_h: float,
                  refs: list[tuple[int, int]], box_px, cfg: TabletopConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """GrabCut (or a plain fill) on the frame's grid; returns (mask, geometric mask, height image), all full size."""
    geo = sel.geometric
    others = ((sel.labels > 0) & ~geo & (sel.areas[sel.labels] >= cfg.min_cluster_px)) | sel.split_off
    below = g.valid & (height_img_m < -3 * min_h)
    H, W, box, valid = g.height, g.width, g.box, g.valid
    if g.step > 1:   # back onto the frame's grid
        sc, Hf, Wf = g.step, frame.height, frame.width

        def up(m):
            return cv2.resize(m.astype(np.uint8), (Wf, Hf), interpolation=cv2.INTER_NEAREST) > 0
        geo, others, below = up(geo), up(others), up(below)
        height_img_m = cv2.resize(height_img_m, (Wf, Hf), interpolation=cv2.INTER_NEAREST)
        refs = [(min(Wf - 1, u * sc), min(Hf - 1, v * sc)) for (u, v) in refs]
        H, W, box = Hf, Wf, box_px
        valid = np.isfinite(frame.depth_m) & (frame.depth_m > 0)
    mask = _refine(frame.color, geo, valid, others, below, box, cfg) if cfg.refine else _fill(geo)
    if box is not None:
        mask &= _box_mask(H, W, box, margin=max(2, int(0.03 * max(box[2] - box[0], box[3] - box[1]))))
    # the prompted pixels must stay in (GrabCut may drop a click on a shadowed face)
    for (u, v) in refs:
        if not mask[v, u]:
            mask |= _fill(geo)
            break
    return mask, geo, height_img_m
