"""Marker detection's settings (`MarkerConfig`): the marker's colour, what makes a dot, and the
thresholds of the change tests; and the registration settings they imply."""
from __future__ import annotations

from dataclasses import dataclass, replace

import cv2

from ..registration import RegistrationConfig


@dataclass(frozen=True)
class MarkerConfig:
    # neon green in OpenCV HSV (H 0..180): pure (0,255,0) is H=60; (57,255,20) ~ H=53
    hue_range: tuple[int, int] = (35, 88)
    min_saturation: int = 90
    min_value: int = 80
    min_green_gain: int = 45      # (G - max(R, B)) must grow by this much vs the original
    min_green_gain_local: int | None = 15  # a dot needs min_beyond_px pixels greener by this than the original's
    min_beyond_px: int = 3                 # greenest pixel within 1 px (None: no such test); see green_change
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


def registration_config(cfg: MarkerConfig) -> RegistrationConfig:
    """The registration's settings as `cfg.register` and `cfg.max_register_px` amend them."""
    rcfg = cfg.registration
    if not cfg.register or cfg.max_register_px != rcfg.max_px:
        rcfg = replace(rcfg, ecc=cfg.register, max_px=cfg.max_register_px)
    return rcfg
