"""A small multirotor model with a PX4-like cascaded position controller, in local NED. Pure.

Enough to show what matters for placement: tracking lag (attitude/motor lag + finite gains),
overshoot, tilt and thrust saturation, drag and wind. Not a rigid-body attitude model: the
attitude loop is collapsed into a first-order lag on the thrust vector (tau ~0.1 s), which is
what the outer position loop sees of it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

G_M_S2 = 9.81


@dataclass
class MultirotorParams:
    mass_kg: float = 1.5
    thrust_to_weight: float = 2.0
    max_tilt_deg: float = 35.0
    attitude_tau_s: float = 0.10       # thrust-vector lag (attitude + motors)
    drag_per_s: float = 0.35           # linear drag coefficient / mass
    # cascaded controller: P on position -> velocity, PI on velocity -> acceleration (PX4 MPC_* like)
    kp_pos_xy: float = 0.95
    kp_pos_z: float = 1.0
    kp_vel_xy: float = 1.8
    ki_vel_xy: float = 0.4
    kp_vel_z: float = 4.0
    ki_vel_z: float = 2.0
    max_vel_xy_m_s: float = 3.0
    max_vel_z_m_s: float = 1.5


@dataclass
class MultirotorState:
    p_ned: np.ndarray = field(default_factory=lambda: np.zeros(3))
    v_ned: np.ndarray = field(default_factory=lambda: np.zeros(3))
    f_ned: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -G_M_S2]))  # specific thrust
    i_vel: np.ndarray = field(default_factory=lambda: np.zeros(3))
    on_ground: bool = True


class Multirotor:
    def __init__(self, params: MultirotorParams | None = None, ground_down_m: float = 0.0):
        self.P = params or MultirotorParams()
        self.s = MultirotorState()
        self.ground_down_m = ground_down_m  # NED z of the ground under home (0 = home level)

    def place(self, p_ned, on_ground: bool) -> None:
        self.s = MultirotorState(p_ned=np.asarray(p_ned, float).copy(), on_ground=on_ground)

    def _thrust_command(self, p_sp, v_ff, a_ff=(0.0, 0.0, 0.0)) -> np.ndarray:
        P, s = self.P, self.s
        v_cmd = v_ff + np.array([P.kp_pos_xy, P.kp_pos_xy, P.kp_pos_z]) * (p_sp - s.p_ned)
        vxy = math.hypot(v_cmd[0], v_cmd[1])
        if vxy > P.max_vel_xy_m_s:
            v_cmd[:2] *= P.max_vel_xy_m_s / vxy
        v_cmd[2] = min(max(v_cmd[2], -P.max_vel_z_m_s), P.max_vel_z_m_s)
        e_v = v_cmd - s.v_ned
        kp = np.array([P.kp_vel_xy, P.kp_vel_xy, P.kp_vel_z])
        ki = np.array([P.ki_vel_xy, P.ki_vel_xy, P.ki_vel_z])
        a_cmd = kp * e_v + ki * s.i_vel + np.asarray(a_ff, float)
        f = a_cmd - np.array([0.0, 0.0, G_M_S2])  # specific thrust needed (points up: negative z)
        # saturate: keep vertical authority first, then limit tilt, then total thrust
        f_max = P.thrust_to_weight * G_M_S2
        f[2] = min(max(f[2], -f_max), -0.1 * G_M_S2)
        max_h = -f[2] * math.tan(math.radians(P.max_tilt_deg))
        h = math.hypot(f[0], f[1])
        saturated = h > max_h
        if saturated:
            f[:2] *= max_h / h
        n = float(np.linalg.norm(f))
        if n > f_max:
            f *= f_max / n
            saturated = True
        return f, e_v, saturated

    def step(self, dt_s: float, p_sp_ned, v_ff_ned, armed: bool, wind_ned=(0.0, 0.0, 0.0),
             a_ff_ned=(0.0, 0.0, 0.0)) -> None:
        s, P = self.s, self.P
        if not armed:
            s.v_ned[:] = 0.0
            s.i_vel[:] = 0.0
            s.f_ned = np.array([0.0, 0.0, 0.0])
            s.on_ground = True
            s.p_ned[2] = self.ground_down_m
            return
        f_cmd, e_v, saturated = self._thrust_command(np.asarray(p_sp_ned, float), np.asarray(v_ff_ned, float), a_ff_ned)
        if not saturated:  # anti-windup: integrate only while the command is achievable
            s.i_vel += e_v * dt_s
            s.i_vel = np.clip(s.i_vel, -3.0, 3.0)
        s.f_ned += (f_cmd - s.f_ned) * min(dt_s / P.attitude_tau_s, 1.0)
        a = s.f_ned + np.array([0.0, 0.0, G_M_S2]) - P.drag_per_s * (s.v_ned - np.asarray(wind_ned, float))
        s.v_ned += a * dt_s
        s.p_ned += s.v_ned * dt_s
        if s.p_ned[2] >= self.ground_down_m:  # ground contact: no penetration, friction stops it
            s.p_ned[2] = self.ground_down_m
            if s.v_ned[2] > 0:
                s.v_ned[:] = 0.0
            s.on_ground = a[2] >= 0.0
        else:
            s.on_ground = False

    def euler_rad(self) -> tuple[float, float, float]:
        """Roll, pitch, yaw of the body whose z axis carries the thrust (yaw held at 0)."""
        f = self.s.f_ned
        if f[2] > -1e-6:
            return 0.0, 0.0, 0.0
        pitch = math.atan2(-f[0], -f[2])
        roll = math.atan2(f[1], math.hypot(f[0], f[2]))
        return roll, pitch, 0.0
