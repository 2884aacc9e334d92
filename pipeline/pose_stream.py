"""A body pose at an image's timestamp, interpolated from the vehicle's own pose stream. Pure.

A camera frame is stamped on the vehicle's clock; the vehicle's estimate arrives as a stream of
timestamped poses. The camera pose of a frame is the body pose at the frame's time (position
linear, attitude slerp between the two bracketing samples) times the camera's extrinsics. Refused,
with the reason, when the stream cannot say where the body was:

* `pose_stale`       - the newest pose is older than the frame by more than `max_pose_age_s`;
* `outside_stream`   - the frame is older than the oldest pose kept (or the stream is empty);
* `estimator_reset`  - the estimator reset between the bracketing poses (reset_counter changed):
                       the two lie in different frames and no blend of them is a pose.

Quaternions are (w, x, y, z), rotating body vectors into world: R_world_body.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .errors import AermaniError


@dataclass(frozen=True, eq=False)
class PoseSample:
    t_s: float                 # on the vehicle's clock (the same clock that stamps its images)
    p_world: np.ndarray        # (3,) body origin in world
    q_world_body: np.ndarray   # (4,) w, x, y, z
    reset_counter: int = 0     # the estimator's reset counter (MAVLink ODOMETRY.reset_counter)

    def T_world_body(self) -> np.ndarray:
        return pose_matrix(self.p_world, self.q_world_body)


class PoseLookupError(AermaniError):
    """No trustworthy body pose at the frame's time; `reason` is one of REASONS."""

    REASONS = ("pose_stale", "outside_stream", "estimator_reset")

    def __init__(self, reason: str, message: str):
        assert reason in self.REASONS, reason
        self.reason = reason
        super().__init__(f"{reason}: {message}")


@dataclass(frozen=True, eq=False)
class PoseLookup:
    T_world_body: np.ndarray
    t_before_s: float          # the bracketing samples (equal when the frame is at or after the newest)
    t_after_s: float
    held_s: float              # > 0: the frame is this much newer than the newest pose (held, within the bound)


def quat_to_matrix(q) -> np.ndarray:
    w, x, y, z = np.asarray(q, float) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def matrix_to_quat(R) -> np.ndarray:
    """(w, x, y, z) with w >= 0, numerically safe for any rotation (largest-diagonal branch)."""
    R = np.asarray(R, float)
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = [0.0] * 4
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    q = np.asarray(q)
    return q if q[0] >= 0 else -q


def slerp(q0, q1, a: float) -> np.ndarray:
    q0, q1 = np.asarray(q0, float), np.asarray(q1, float)
    q0, q1 = q0 / np.linalg.norm(q0), q1 / np.linalg.norm(q1)
    d = float(q0 @ q1)
    if d < 0:  # the shorter way round: q and -q are the same rotation
        q1, d = -q1, -d
    if d > 0.9995:  # nearly equal: normalised lerp avoids dividing by sin(~0)
        q = q0 + a * (q1 - q0)
        return q / np.linalg.norm(q)
    th = np.arccos(d)
    return (np.sin((1 - a) * th) * q0 + np.sin(a * th) * q1) / np.sin(th)


def pose_matrix(p, q) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = quat_to_matrix(q)
    T[:3, 3] = np.asarray(p, float)
    return T


def rotation_angle_deg(R_a, R_b) -> float:
    """Angle of the rotation that takes R_a to R_b."""
    c = (np.trace(np.asarray(R_a).T @ np.asarray(R_b)) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def body_pose_at(samples: Sequence[PoseSample], t_s: float, max_pose_age_s: float) -> PoseLookup:
    """T_world_body at t_s from time-ordered samples (see the module doc for the refusals)."""
    if not samples:
        raise PoseLookupError("outside_stream", "no pose received yet: is the vehicle's pose stream "
                                                "(ODOMETRY) subscribed and flowing?")
    newest, oldest = samples[-1], samples[0]
    if t_s > newest.t_s:
        age = t_s - newest.t_s
        if age > max_pose_age_s:
            raise PoseLookupError("pose_stale", f"the newest pose is {age * 1000:.0f} ms older than the frame "
                                                f"(bound {max_pose_age_s * 1000:.0f} ms): the pose stream lags or "
                                                "stopped; wait for it or raise the ODOMETRY rate")
        return PoseLookup(newest.T_world_body(), newest.t_s, newest.t_s, age)
    if t_s < oldest.t_s:
        raise PoseLookupError("outside_stream", f"the frame (t={t_s:.3f} s) is older than the oldest pose kept "
                                                f"(t={oldest.t_s:.3f} s): capture a fresh frame or keep a longer "
                                                "pose history")
    ts = np.fromiter((s.t_s for s in samples), float, len(samples))
    i = int(np.searchsorted(ts, t_s, side="right"))  # samples[i-1].t_s <= t_s < samples[i].t_s
    if i >= len(samples):  # t_s == newest
        return PoseLookup(newest.T_world_body(), newest.t_s, newest.t_s, 0.0)
    a_s, b_s = samples[i - 1], samples[i]
    if a_s.reset_counter != b_s.reset_counter:
        raise PoseLookupError("estimator_reset", f"the estimator reset between the poses at t={a_s.t_s:.3f} s "
                                                 f"and t={b_s.t_s:.3f} s around the frame (reset counter "
                                                 f"{a_s.reset_counter} -> {b_s.reset_counter}): capture again")
    a = (t_s - a_s.t_s) / (b_s.t_s - a_s.t_s)
    p = (1 - a) * np.asarray(a_s.p_world, float) + a * np.asarray(b_s.p_world, float)
    q = slerp(a_s.q_world_body, b_s.q_world_body, a)
    return PoseLookup(pose_matrix(p, q), a_s.t_s, b_s.t_s, 0.0)
