"""What the generator builds: the categories, the held objects, and the camera and retry settings."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ...geometry import CameraIntrinsics
from ..noise import StereoNoiseModel

CATEGORIES = ("direct_surface", "relative_positioning", "semantic_disambiguation", "variable_texture")
GENERATOR_VERSION = 1

# held objects: name, shape, size (box: sx, sy, sz | cyl: r, h), albedo
HELD_OBJECTS = [
    ("battery", "box", (0.05, 0.08, 0.035), (0.95, 0.8, 0.1)),
    ("soda can", "cyl", (0.033, 0.12), (0.8, 0.1, 0.1)),
    ("sponge", "box", (0.09, 0.06, 0.03), (0.95, 0.9, 0.3)),
    ("wooden block", "box", (0.05, 0.05, 0.05), (0.7, 0.5, 0.3)),
    ("roll of tape", "cyl", (0.045, 0.05), (0.85, 0.85, 0.8)),
    ("small parcel", "box", (0.10, 0.07, 0.06), (0.6, 0.45, 0.3)),
    ("juice box", "box", (0.06, 0.04, 0.10), (0.9, 0.5, 0.1)),
    ("spice jar", "cyl", (0.025, 0.09), (0.55, 0.3, 0.2)),
]


@dataclass
class GenConfig:
    # ZED 2i at HD720 with the 4 mm lens option (72 deg horizontal field of view)
    width: int = 1280
    height: int = 720
    hfov_deg: float = 72.0
    distance_m: tuple[float, float] = (1.0, 2.5)
    topdown_frac: float = 0.3                # share of near top-down views
    oblique_elev_deg: tuple[float, float] = (45.0, 74.0)
    topdown_elev_deg: tuple[float, float] = (78.0, 89.5)
    border_px: int = 40                      # the GT pixel keeps this far from the image border
    clearance_m: float = 0.03                # free margin around the footprint on the support
    camera_tries: int = 30
    layout_tries: int = 30
    noise: StereoNoiseModel = field(default_factory=StereoNoiseModel)

    def intrinsics(self) -> CameraIntrinsics:
        f = (self.width / 2) / np.tan(np.deg2rad(self.hfov_deg) / 2)
        return CameraIntrinsics(fx=f, fy=f, cx=(self.width - 1) / 2, cy=(self.height - 1) / 2,
                                width=self.width, height=self.height)

