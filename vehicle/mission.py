"""The whole flight as one time-parametrized body path in the world frame. Pure; no I/O.

mission = [takeoff at home xy (if landed)] + [straight move to the plan's first sample (if the
vehicle is farther than a tolerance from it)] + the placement plan (gripper -> body) .
Everything the vehicle will be told to do is in here, so it can be fence- and speed-checked
before arming.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.trajectory import Trajectory

from .frames import DEFAULT_P_BODY_GRIPPER, gripper_to_body

PRE_PHASES = ("takeoff", "approach")


@dataclass(frozen=True, eq=False)
class Mission:
    t_s: np.ndarray        # (N,) from 0
    p_body_world: np.ndarray  # (N,3)
    v_world: np.ndarray    # (N,3) feed-forward
    phase: tuple[str, ...]
    t_release_s: float     # mission time at which the gripper should open
    release_p_world: np.ndarray  # planned gripper point at release
    p_body_gripper: np.ndarray
    t_descent_s: float | None = None  # mission time the vertical descent starts (the approach pose)
    yaw_world_deg: np.ndarray | None = None  # (N,) the plan's gripper yaw (world ENU, deg, continuous); None = PX4 yaw 0
    release_yaw_world_deg: float | None = None
    kind: str = "place"   # "place" (descend, release, retract) or "move" (vehicle/move.py: fly there and hold)

    def yaw_at(self, t: float) -> float | None:
        """The planned world yaw (deg) at mission time t, None when the plan has no yaw."""
        if self.yaw_world_deg is None:
            return None
        return float(np.interp(float(t), self.t_s, self.yaw_world_deg))

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1])

    @property
    def p_gripper_world(self) -> np.ndarray:
        return self.p_body_world + self.p_body_gripper

    def acceleration(self, t: float) -> np.ndarray:
        """Feed-forward acceleration at mission time t: the slope of the interpolated velocity (zero
        outside the mission), for an autopilot that should decelerate with the profile instead of
        after it (ExecutorConfig.acceleration_feedforward)."""
        ts = self.t_s
        if t <= ts[0] or t >= ts[-1]:
            return np.zeros(3)
        i = self._segment(t)
        return (self.v_world[i + 1] - self.v_world[i]) / (ts[i + 1] - ts[i])

    def _segment(self, t: float) -> int:
        """Index i of the samples [i, i + 1] around mission time t (clamped to the first / last)."""
        return min(max(int(np.searchsorted(self.t_s, float(t), side="right")) - 1, 0), len(self.t_s) - 2)

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, str]:
        ts = self.t_s
        t = min(max(float(t), ts[0]), ts[-1])
        i = self._segment(t)
        a = (t - ts[i]) / (ts[i + 1] - ts[i])
        p = (1 - a) * self.p_body_world[i] + a * self.p_body_world[i + 1]
        v = (1 - a) * self.v_world[i] + a * self.v_world[i + 1]
        return p, v, self.phase[i if a < 1.0 else i + 1]


def straight_move(p0, p1, v_max_m_s: float, a_max_m_s2: float, dt_s: float = 0.05) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rest-to-rest straight line with a trapezoidal speed profile. Returns t, p (N,3), v (N,3)."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    d = float(np.linalg.norm(p1 - p0))
    if d < 1e-6:
        return np.array([0.0, dt_s]), np.stack([p0, p0]), np.zeros((2, 3))
    u = (p1 - p0) / d
    t_acc = v_max_m_s / a_max_m_s2
    if a_max_m_s2 * t_acc ** 2 >= d:  # triangular: never reaches v_max
        t_acc = np.sqrt(d / a_max_m_s2)
        v_peak, t_cruise = a_max_m_s2 * t_acc, 0.0
    else:
        v_peak = v_max_m_s
        t_cruise = (d - a_max_m_s2 * t_acc ** 2) / v_max_m_s
    T = 2 * t_acc + t_cruise
    n = max(int(np.ceil(T / dt_s)), 1)
    t = np.linspace(0.0, T, n + 1)
    s = np.empty_like(t)
    sd = np.empty_like(t)
    for k, tk in enumerate(t):
        if tk < t_acc:
            s[k], sd[k] = 0.5 * a_max_m_s2 * tk ** 2, a_max_m_s2 * tk
        elif tk < t_acc + t_cruise:
            s[k], sd[k] = 0.5 * a_max_m_s2 * t_acc ** 2 + v_peak * (tk - t_acc), v_peak
        else:
            td = T - tk
            s[k], sd[k] = d - 0.5 * a_max_m_s2 * td ** 2, a_max_m_s2 * td
    s[-1], sd[-1] = d, 0.0
    return t, p0 + s[:, None] * u, sd[:, None] * u


def build_mission(plan: Trajectory, p_body_now_world, landed: bool, *,
                  p_body_gripper=DEFAULT_P_BODY_GRIPPER, start_tolerance_m: float = 0.3,
                  move_speed_m_s: float = 0.5, move_accel_m_s2: float = 0.5,
                  transit_speed_max_m_s: float | None = None, dt_s: float = 0.05) -> Mission:
    """Prepend takeoff (if landed: straight up at the current xy to the first sample's altitude)
    and a straight move (if the vehicle is more than start_tolerance_m from the first sample).
    transit_speed_max_m_s slows the plan's transit phase (same path, time stretched) to what the
    vehicle tracks without overshooting the approach pose; the descent and release are flown as
    planned."""
    off = np.asarray(p_body_gripper, float)
    p_plan = gripper_to_body(plan.p_world, off)
    ts, ps, vs, phs, ys = [], [], [], [], []
    t_end = 0.0
    cur = np.asarray(p_body_now_world, float)
    y_plan = None if plan.yaw_deg is None else np.asarray(plan.yaw_deg, float)

    def add(t, p, v, phase, yaw=None):
        nonlocal t_end, cur
        skip = 1 if ts else 0  # a later segment's first sample repeats the previous end
        labels = [phase] * len(t) if isinstance(phase, str) else list(phase)
        ts.append(t[skip:] + t_end)
        ps.append(p[skip:])
        vs.append(v[skip:])
        phs.extend(labels[skip:])
        if y_plan is not None:   # before the plan: its first yaw (the held one)
            ys.append((np.full(len(t), y_plan[0]) if yaw is None else yaw)[skip:])
        t_end = float(ts[-1][-1])
        cur = p[-1]

    if landed:
        top = np.array([cur[0], cur[1], p_plan[0, 2]])
        add(*straight_move(cur, top, move_speed_m_s, move_accel_m_s2, dt_s), "takeoff")
    if landed or np.linalg.norm(p_plan[0] - cur) > start_tolerance_m:
        add(*straight_move(cur, p_plan[0], move_speed_m_s, move_accel_m_s2, dt_s), "approach")
    t_plan0 = t_end
    t_rel, v_plan = _stretch_transit(plan.t_s - plan.t_s[0], plan.v_world, plan.phase, transit_speed_max_m_s)
    add(t_rel, p_plan, v_plan, plan.phase, y_plan)
    i_desc = [i for i, ph in enumerate(plan.phase) if ph == "descent"]
    t_descent = t_plan0 + float(t_rel[max(i_desc[0] - 1, 0)]) if i_desc else None
    t = np.concatenate(ts)
    # a zero-length first segment would leave duplicate times; drop them
    keep = np.concatenate([[True], np.diff(t) > 1e-9])
    return Mission(t_s=t[keep], p_body_world=np.concatenate(ps)[keep], v_world=np.concatenate(vs)[keep],
                   phase=tuple(np.array(phs, dtype=object)[keep]),
                   t_release_s=t_plan0 + float(np.interp(plan.t_release_s - plan.t_s[0], plan.t_s - plan.t_s[0], t_rel)),
                   release_p_world=np.asarray(plan.release_p_world, float), p_body_gripper=off,
                   t_descent_s=t_descent, yaw_world_deg=None if y_plan is None else np.concatenate(ys)[keep],
                   release_yaw_world_deg=plan.release_yaw_deg)


def _stretch_transit(t_s: np.ndarray, v_world: np.ndarray, phase, v_max_m_s: float | None):
    """Time of the leading transit samples scaled by k = peak speed / v_max (k >= 1), their
    velocities divided by k; later samples shifted by the added time."""
    t_s, v_world = np.asarray(t_s, float), np.asarray(v_world, float)
    n = 0
    while n < len(phase) and phase[n] == "transit":
        n += 1
    if v_max_m_s is None or n < 2:
        return t_s, v_world
    k = float(np.max(np.linalg.norm(v_world[:n], axis=1))) / v_max_m_s
    if k <= 1.0:
        return t_s, v_world
    t, v = t_s.copy(), v_world.copy()
    t[:n] = t_s[0] + (t_s[:n] - t_s[0]) * k
    t[n:] = t_s[n:] + (t[n - 1] - t_s[n - 1])
    v[:n] = v_world[:n] / k
    return t, v
