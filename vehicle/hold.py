"""The executor's rules at the descent and the release hold, as small pure pieces (no I/O, no clocks
of their own) so each can be tested alone. World frame, metres, seconds."""
from __future__ import annotations

from collections import deque

import numpy as np


def descent_tracking_error_m(d_world) -> float:
    """Tracking error while descending onto the surface: the horizontal error, plus any drop below
    the plan. Lagging above a descending setpoint is the safe side (PX4 trails a 0.25 m/s descent by
    ~5-10 cm) and is not counted; d_world = measured - planned body position."""
    d = np.asarray(d_world, float)
    return float(np.hypot(np.hypot(d[0], d[1]), min(0.0, d[2])))


class WindowedVelocity:
    """The mean velocity over the last window_s. The published velocity carries 0.03-0.05 m/s of fast
    noise (the output predictor integrates the IMU between fusions), while what the next second's
    drift follows is its slow part: the release gate's speed is this mean."""

    def __init__(self, window_s: float):
        self.window_s = float(window_s)
        self._hist: deque[tuple[float, np.ndarray]] = deque()

    def add(self, t_s: float, v_world) -> None:
        self._hist.append((float(t_s), np.asarray(v_world, float)))
        while self._hist and self._hist[0][0] < t_s - self.window_s:
            self._hist.popleft()

    def speed_m_s(self) -> float:
        if not self._hist:
            return float("inf")
        return float(np.linalg.norm(np.mean([v for _, v in self._hist], axis=0)))


class HoldTrim:
    """A slow, bounded integral trim of the setpoint at a hold. An autopilot's position loop can leave
    a steady offset of a few cm (PX4 on SIH: 1.5-3 cm in z over the release wait); the trim moves the
    setpoint against the measured error at gain_per_s (1/s), each axis within +-max_m, and only while
    the vehicle is still (a moving vehicle's error is transient, not an offset)."""

    def __init__(self, gain_per_s: float, max_m: float):
        self.gain_per_s, self.max_m = float(gain_per_s), float(max_m)
        self.trim_world = np.zeros(3)

    def update(self, err_world, dt_s: float, still: bool) -> np.ndarray:
        """err_world = measured - wanted position; returns the trim to add to the setpoint."""
        if self.gain_per_s > 0 and still:
            self.trim_world = np.clip(self.trim_world - self.gain_per_s * dt_s * np.asarray(err_world, float),
                                      -self.max_m, self.max_m)
        return self.trim_world


class Dwell:
    """True once a condition has held without a break for dwell_s: settled, not passing through. A
    vehicle swinging through the release point meets "within 1 cm" for a tick or two; the gripper
    then opens over the next second (PX4: ACCEPTED ~1.07 s after the command) wherever the swing goes."""

    def __init__(self, dwell_s: float):
        self.dwell_s = float(dwell_s)
        self._since: float | None = None

    def update(self, t_s: float, ok: bool) -> bool:
        if not ok:
            self._since = None
            return False
        if self._since is None:
            self._since = float(t_s)
        return t_s - self._since >= self.dwell_s - 1e-9
