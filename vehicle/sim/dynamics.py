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
    # heading: P on the yaw error, rate-limited (PX4 MC_YAW_P / MPC_YAWRAUTO_MAX like)
    kp_yaw_per_s: float = 2.8
    max_yaw_rate_dps: float = 60.0


@dataclass
class MultirotorState:
    p_ned: np.ndarray = field(default_factory=lambda: np.zeros(3))
    v_ned: np.ndarray = field(default_factory=lambda: np.zeros(3))
    f_ned: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -G_M_S2]))  # specific thrust
    i_vel: np.ndarray = field(default_factory=lambda: np.zeros(3))
    on_ground: bool = True
    yaw_rad: float = 0.0     # NED heading


class Multirotor:
    def __init__(self, params: MultirotorParams | None = None, ground_down_m: float = 0.0):
        self.P = params or MultirotorParams()
        self.s = MultirotorState()
        self.ground_down_m = ground_down_m  # NED z of the ground under home (0 = home level)

    def place(self, p_ned, on_ground: bool, yaw_rad: float = 0.0) -> None:
        self.s = MultirotorState(p_ned=np.asarray(p_ned, float).copy(), on_ground=on_ground, yaw_rad=float(yaw_rad))

    def _step_yaw(self, dt_s: float, yaw_sp_rad: float | None) -> None:
        """Turn towards the yaw setpoint the short way, at most max_yaw_rate_dps (None: hold the heading)."""
        if yaw_sp_rad is None or not math.isfinite(yaw_sp_rad) or self.s.on_ground:
            return
        e = (yaw_sp_rad - self.s.yaw_rad + math.pi) % (2 * math.pi) - math.pi
        r_max = math.radians(self.P.max_yaw_rate_dps)
        rate = min(max(self.P.kp_yaw_per_s * e, -r_max), r_max)
        y = self.s.yaw_rad + rate * dt_s
        self.s.yaw_rad = (y + math.pi) % (2 * math.pi) - math.pi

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
             a_ff_ned=(0.0, 0.0, 0.0), yaw_sp_rad: float | None = None) -> None:
        s, P = self.s, self.P
        if armed:
            self._step_yaw(dt_s, yaw_sp_rad)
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
        """Roll, pitch, yaw of the body whose z axis carries the thrust, at its heading."""
        f, yaw = self.s.f_ned, self.s.yaw_rad
        if f[2] > -1e-6:
            return 0.0, 0.0, yaw
        c, s = math.cos(yaw), math.sin(yaw)
        fx, fy = c * f[0] + s * f[1], -s * f[0] + c * f[1]   # the thrust in the heading's frame
        pitch = math.atan2(-fx, -f[2])
        roll = math.atan2(fy, math.hypot(fx, f[2]))
        return roll, pitch, yaw
