"""The geometry's working grid: the frame's depth on every `step`-th pixel, with the rays to it.

A large frame's geometry runs on every 2nd pixel (GrabCut puts the edge back at full resolution):
4x less work at 1280x720 for the same IoU."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...geometry import RGBDFrame
from ..base import SegmentPrompt
from .config import TabletopConfig
from .plane import _Plane


@dataclass(frozen=True, eq=False)
class WorkGrid:
    step: int                  # frame pixels per grid pixel along each axis
    depth_m: np.ndarray        # (H, W) float32, 0 where there is no reading
    valid: np.ndarray          # (H, W) bool: a depth reading
    x_ray: np.ndarray          # (1, W) float32: (u - cx) / fx on this grid
    y_ray: np.ndarray          # (H, 1) float32: (v - cy) / fy
    fx_px: float               # focal length on this grid
    box: tuple[int, int, int, int] | None          # the prompt's box on this grid
    points: list[tuple[float, float]]              # the prompt's clicks on this grid

    @property
    def height(self) -> int:
        return self.depth_m.shape[0]

    @property
    def width(self) -> int:
        return self.depth_m.shape[1]


def work_grid(frame: RGBDFrame, prompt: SegmentPrompt, box: tuple[int, int, int, int] | None,
              cfg: TabletopConfig) -> WorkGrid:
    """box: the prompt's box clipped to the frame (frame pixels)."""
    H, W = frame.height, frame.width
    sc = max(1, int(np.ceil(max(H, W) / cfg.work_max_side))) if cfg.work_max_side else 1
    if sc > 1:
        H, W = (H + sc - 1) // sc, (W + sc - 1) // sc
        if box is not None:
            box = (box[0] // sc, box[1] // sc, -(-box[2] // sc), -(-box[3] // sc))
    pts = [(min(W - 1.0, u / sc), min(H - 1.0, v / sc)) for (u, v) in prompt.points]
    z = frame.depth_m[::sc, ::sc]
    valid = np.isfinite(z) & (z > 0)
    z = np.where(valid, z, 0).astype(np.float32)
    intr = frame.intrinsics
    fx, fy, cx, cy = intr.fx / sc, intr.fy / sc, intr.cx / sc, intr.cy / sc
    xr = ((np.arange(W, dtype=np.float32) - cx) / fx)[None, :]
    yr = ((np.arange(H, dtype=np.float32) - cy) / fy)[:, None]
    return WorkGrid(sc, z, valid, xr, yr, fx, box, pts)


def heights_at(g: WorkGrid, p: _Plane, vv: np.ndarray, uu: np.ndarray) -> np.ndarray:
    """Height (m) above plane p of the grid pixels (vv, uu)."""
    zz = g.depth_m[vv, uu]
    return zz * (p.n[0] * g.x_ray[0, uu] + p.n[1] * g.y_ray[vv, 0] + p.n[2]) + p.d


def height_image(g: WorkGrid, p: _Plane) -> np.ndarray:
    """Height (m) above plane p of every grid pixel, float32 (z * (n . ray) + d: no cloud needed)."""
    n = p.n.astype(np.float32)
    return g.depth_m * (n[0] * g.x_ray + n[1] * g.y_ray + n[2]) + np.float32(p.d)
