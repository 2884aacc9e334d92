"""The vehicle's pose stream as the console reads it (MAVLink ODOMETRY through the raw link),
kept as a short time-ordered history for frame -> scene lookups. Thread-safe: MAVSDK's reader
appends while a capture reads."""
from __future__ import annotations

import threading
import time
from collections import deque

import numpy as np

from pipeline.pose_stream import PoseSample, matrix_to_quat, quat_to_matrix

from .. import frames

_R_FRD_FLU = np.diag([1.0, -1.0, -1.0])   # body FLU axes in FRD (x forward both; y, z flipped)
_R_ENU_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def odometry_to_sample(fields: dict, T_world_home: np.ndarray | None = None) -> PoseSample:
    """A MAVLink ODOMETRY (pose of body FRD in local NED, time_usec on the vehicle's clock) as a
    world/FLU PoseSample."""
    p_world = frames.ned_to_world((fields["x"], fields["y"], fields["z"]), T_world_home)
    R_ned_frd = quat_to_matrix(fields["q"])
    R_world_home = np.eye(3) if T_world_home is None else np.asarray(T_world_home, float)[:3, :3]
    R_world_body = R_world_home @ _R_ENU_NED @ R_ned_frd @ _R_FRD_FLU
    return PoseSample(t_s=float(fields["time_usec"]) * 1e-6, p_world=np.asarray(p_world, float),
                      q_world_body=matrix_to_quat(R_world_body), reset_counter=int(fields.get("reset_counter", 0)))


class PoseBuffer:
    def __init__(self, history_s: float = 5.0, T_world_home: np.ndarray | None = None):
        self.history_s = float(history_s)
        self.T_world_home = T_world_home
        self._q: deque[PoseSample] = deque()
        self._lock = threading.Lock()
        self._cv = threading.Condition(self._lock)

    def add(self, s: PoseSample) -> None:
        with self._cv:
            if self._q and s.t_s <= self._q[-1].t_s:
                if s.t_s < self._q[-1].t_s - 1.0:   # the vehicle's clock went back (reboot): start over
                    self._q.clear()
                else:
                    return                          # a duplicate or reordered message
            self._q.append(s)
            while self._q and self._q[0].t_s < s.t_s - self.history_s:
                self._q.popleft()
            self._cv.notify_all()

    def on_odometry(self, fields: dict) -> None:
        """MavLink.watch("ODOMETRY", buffer.on_odometry)."""
        self.add(odometry_to_sample(fields, self.T_world_home))

    def samples(self) -> list[PoseSample]:
        with self._lock:
            return list(self._q)

    def wait_covering(self, t_s: float, timeout_s: float) -> list[PoseSample]:
        """The samples once one is at or after t_s, or as they are at the timeout (the lookup then
        says why it refuses)."""
        end = time.monotonic() + timeout_s
        with self._cv:
            while not (self._q and self._q[-1].t_s >= t_s):
                left = end - time.monotonic()
                if left <= 0:
                    break
                self._cv.wait(left)
            return list(self._q)
