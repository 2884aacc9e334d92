"""The tabletop segmenter's options."""
from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict


class TabletopConfig(BaseModel):
    """Validated: CLI and API values arrive as strings ("0.5", "false") and are coerced by type;
    an unknown option or a wrong type is refused naming the field."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    plane_dist_m: float = 0.008       # RANSAC inlier distance
    plane_iters: int = 60
    plane_points: int = 8000          # RANSAC on about this many pixels (a regular subsample) ...
    max_planes: int = 3               # ... of the whole view and of the window around the prompt
    local_window: float = 0.5         # that window's side, as a share of the image's larger side
    min_plane_frac: float = 0.04      # of the sampled points; smaller planes are object faces
    min_local_plane_frac: float = 0.12  # the same in the window around the prompt
    up_max_angle_deg: float = 20.0    # the support's normal within this of up (world +z, or the largest plane's)
    use_gravity: Literal["auto"] | bool = "auto"  # auto: when T_world_cam is not the identity
    min_height_m: tuple[float, float] = (0.004, 0.015)   # adaptive above-plane threshold, clamped
    max_height_m: float = 1.0
    on_plane_gap_m: float = 0.08      # a click on a plane with the next support this far below: on the table
    edge_abs_m: float = 0.008         # neighbour depth jump that separates clusters ...
    edge_rel: float = 0.015           # ... + this share of the depth
    min_cluster_px: int = 40
    search_px: int = 6                # a click without depth or between clusters looks this far
    concave_split: bool = True
    concave_baseline_m: float = 0.008  # normals and the crease test over about this distance
    concave_thr: float = 0.6          # (n_i - n_j) . (p_i - p_j) / |p_i - p_j| below minus this = concave crease
    refine: bool = True
    grabcut_iters: int = 2
    grabcut_max_side: int = 128       # the crop is downscaled to this for GrabCut
    work_max_side: int = 800          # geometry on every 2nd pixel above this size (0: always full)
    seed: int = 0
