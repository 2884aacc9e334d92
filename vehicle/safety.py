"""Pre-flight checks on a whole mission: geofence box and speed limit. Pure; no I/O.

A mission that fails here is refused before anything is armed or moved.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.errors import AermaniError

from .status import VehicleStatus


class VehicleError(AermaniError):
    """A vehicle-side failure; `vehicle_status` is the outcome reported to the operator."""

    def __init__(self, vehicle_status: VehicleStatus, message: str):
        super().__init__(message)
        self.vehicle_status = vehicle_status


@dataclass(frozen=True)
class Geofence:
    """Axis-aligned box in the world frame (metres). Points on the boundary are inside."""

    min_world: tuple[float, float, float] = (-10.0, -10.0, -0.1)
    max_world: tuple[float, float, float] = (10.0, 10.0, 6.0)

    def __post_init__(self) -> None:
        lo, hi = np.asarray(self.min_world, float), np.asarray(self.max_world, float)
        if lo.shape != (3,) or hi.shape != (3,) or np.any(lo >= hi):
            raise ValueError(f"geofence: min {self.min_world} must be below max {self.max_world} on every axis")

    def outside(self, p_world: np.ndarray) -> np.ndarray:
        """Boolean mask of the (N,3) points that lie outside the box."""
        p = np.atleast_2d(p_world)
        return np.any((p < np.asarray(self.min_world)) | (p > np.asarray(self.max_world)), axis=1)

    def describe(self) -> str:
        return f"box {list(self.min_world)}..{list(self.max_world)}"


def check_fence(p_world: np.ndarray, fence: Geofence, what: str, t_s: np.ndarray | None = None) -> None:
    """Raise if any point leaves the fence (a Geofence box, or vehicle.fence.PolygonGeofence). The box
    is convex, so straight segments between inside samples stay inside: checking the samples is
    enough; the polygon checks the segments too."""
    bad = np.flatnonzero(fence.outside(p_world))
    if bad.size:
        i = int(bad[0])
        when = f" at t={t_s[i]:.2f} s" if t_s is not None else ""
        p = np.round(np.atleast_2d(p_world)[i], 3).tolist()
        raise VehicleError(VehicleStatus.GEOFENCE_VIOLATION,
                           f"{what} leaves the geofence{when}: point {p} is outside the {fence.describe()} "
                           f"({bad.size} samples outside); "
                           "re-plan inside the fence or widen it")


def check_speed(t_s: np.ndarray, p_world: np.ndarray, v_world: np.ndarray, max_speed_m_s: float, what: str) -> None:
    """Both the feed-forward velocity and the speed implied by consecutive samples must stay below
    the limit (a plan could lie in either)."""
    v_ff = float(np.max(np.linalg.norm(v_world, axis=1))) if len(v_world) else 0.0
    dt = np.diff(t_s)
    v_fd = float(np.max(np.linalg.norm(np.diff(p_world, axis=0), axis=1) / dt)) if len(dt) else 0.0
    worst = max(v_ff, v_fd)
    # 2% slack: linear interpolation of a smooth profile overshoots its own v_max slightly.
    if worst > max_speed_m_s * 1.02:
        raise VehicleError(VehicleStatus.SPEED_LIMIT,
                           f"{what} needs {worst:.2f} m/s, above the {max_speed_m_s:.2f} m/s limit; "
                           "re-plan with a lower velocity limit or raise max_speed_m_s")
