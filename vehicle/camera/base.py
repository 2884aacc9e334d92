"""What a camera source gives: timestamped RGB-D frames with their intrinsics.

A source never says where the camera was: the pose comes from the vehicle's own pose stream at the
frame's timestamp (vehicle/camera/scene.py), so a simulated camera and a real one take one path."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from pipeline.errors import AermaniError
from pipeline.geometry import CameraIntrinsics


class CameraError(AermaniError):
    """A camera source could not give a frame (not reachable, timed out, malformed data)."""


@dataclass(frozen=True, eq=False)
class CameraFrame:
    color: np.ndarray              # uint8 HxWx3 RGB
    depth_m: np.ndarray            # float32 HxW metres, 0 = no reading
    intrinsics: CameraIntrinsics
    t_s: float                     # exposure time on the vehicle's clock (the clock of its pose stream)
    seq: int = 0
    source: str = ""
    meta: dict = field(default_factory=dict)  # source-specific; a simulator's truth lives here, for tests only

    def __post_init__(self) -> None:
        h, w = self.depth_m.shape[:2]
        if self.color.shape != (h, w, 3) or self.color.dtype != np.uint8:
            raise CameraError(f"{self.source or 'camera'} frame {self.seq}: colour must be uint8 {h}x{w}x3 "
                              f"registered to depth, got {self.color.dtype} {self.color.shape}")
        if (self.intrinsics.width, self.intrinsics.height) != (w, h):
            raise CameraError(f"{self.source or 'camera'} frame {self.seq}: intrinsics are for "
                              f"{self.intrinsics.width}x{self.intrinsics.height}, the image is {w}x{h}")


@runtime_checkable
class CameraSource(Protocol):
    """A camera: `grab` returns a frame taken now (or the newest one), raising CameraError."""

    name: str

    def grab(self, timeout_s: float = 2.0) -> CameraFrame: ...

    def close(self) -> None: ...
