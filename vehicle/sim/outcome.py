"""Where a released object comes to rest: a vertical drop onto the scene's ground model. Pure
(loading the task is the caller's business).

The ground model is the scene depth back-projected into the world; the support height under a
release point is the highest scene point within a small xy radius (the object's footprint), or
the floor (z = floor_z_world) where the camera saw nothing there.
"""
from __future__ import annotations

import numpy as np


class GroundModel:
    def __init__(self, p_world: np.ndarray | None = None, floor_z_world: float = 0.0, radius_m: float = 0.03):
        self.p_world = np.zeros((0, 3)) if p_world is None else np.asarray(p_world, float).reshape(-1, 3)
        self.floor_z_world = float(floor_z_world)
        self.radius_m = float(radius_m)

    @classmethod
    def from_frame(cls, frame, stride: int = 2, **kw) -> "GroundModel":
        """From a pipeline RGBDFrame (depth + K + T_world_cam)."""
        from pipeline.geometry import depth_to_points_cam, transform_points
        p_cam, _ = depth_to_points_cam(frame.depth_m, frame.intrinsics, stride=stride)
        return cls(transform_points(frame.T_world_cam, p_cam), **kw)

    def height_at(self, x: float, y: float, below_z: float = np.inf) -> float:
        """Top of the support under (x, y): highest point within radius that is below `below_z`
        (the object falls from there, so anything above it is not what it lands on)."""
        if len(self.p_world):
            d2 = (self.p_world[:, 0] - x) ** 2 + (self.p_world[:, 1] - y) ** 2
            z = self.p_world[d2 <= self.radius_m ** 2, 2]
            z = z[z <= below_z]
            if z.size:
                return float(max(z.max(), self.floor_z_world))
        return self.floor_z_world


def drop(ground: GroundModel, p_release_world) -> np.ndarray:
    """Rest position of the object's base point released at p_release_world (falls straight down)."""
    x, y, z = (float(v) for v in p_release_world)
    return np.array([x, y, min(z, ground.height_at(x, y, below_z=z + 0.01))])
