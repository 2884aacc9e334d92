"""World ENU <-> PX4 local NED, and gripper point <-> vehicle body point. Pure functions.

Frames:
  world  z-up, right-handed (ENU-like), metres; the planner's frame.
  home   the vehicle's local origin (where PX4's EKF puts (0,0,0)), axes ENU; T_world_home places it
         in the world (identity by default: home = world origin).
  ned    PX4 local NED at home: x north = home y, y east = home x, z down = -home z.

Yaw: the plan may turn the gripper (issue #23); its yaw is world ENU (about +z, 0 = world x),
PX4's is NED (about down, 0 = north): yaw_ned = 90 deg - yaw_home_enu, with home's own yaw taken
off first. Without a planned yaw the vehicle holds PX4 yaw 0 (facing north). The gripper sits on
the body's vertical axis, so the gripper offset is a fixed world vector at any yaw. This module is
the only place the ENU/NED swap and the gripper offset are applied.
"""
from __future__ import annotations

import numpy as np

# ENU -> NED: swap x/y, negate z. It is its own inverse.
_R_NED_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])

# Position of the gripper point in the body frame (FLU): 0.35 m below the body centre.
DEFAULT_P_BODY_GRIPPER = (0.0, 0.0, -0.35)


def _pts(p) -> tuple[np.ndarray, bool]:
    a = np.asarray(p, dtype=float)
    return np.atleast_2d(a), a.ndim == 1


def world_to_ned(p_world, T_world_home: np.ndarray | None = None) -> np.ndarray:
    """World points (3,) or (N,3) -> PX4 local NED positions."""
    p, single = _pts(p_world)
    if T_world_home is not None:
        R, t = T_world_home[:3, :3], T_world_home[:3, 3]
        p = (p - t) @ R  # = R.T @ (p - t): world -> home
    out = p @ _R_NED_ENU.T
    return out[0] if single else out


def ned_to_world(p_ned, T_world_home: np.ndarray | None = None) -> np.ndarray:
    p, single = _pts(p_ned)
    p_home = p @ _R_NED_ENU.T
    if T_world_home is not None:
        p_home = p_home @ T_world_home[:3, :3].T + T_world_home[:3, 3]
    return p_home[0] if single else p_home


def vel_world_to_ned(v_world, T_world_home: np.ndarray | None = None) -> np.ndarray:
    """Velocities rotate but do not translate."""
    v, single = _pts(v_world)
    if T_world_home is not None:
        v = v @ T_world_home[:3, :3]
    out = v @ _R_NED_ENU.T
    return out[0] if single else out


def vel_ned_to_world(v_ned, T_world_home: np.ndarray | None = None) -> np.ndarray:
    v, single = _pts(v_ned)
    v = v @ _R_NED_ENU.T
    if T_world_home is not None:
        v = v @ T_world_home[:3, :3].T
    return v[0] if single else v


def _home_yaw_deg(T_world_home: np.ndarray | None) -> float:
    if T_world_home is None:
        return 0.0
    return float(np.degrees(np.arctan2(T_world_home[1, 0], T_world_home[0, 0])))


def wrap_deg(a: float) -> float:
    """Angle in [-180, 180)."""
    return float((float(a) + 180.0) % 360.0 - 180.0)


def yaw_world_to_ned_deg(yaw_world_deg: float, T_world_home: np.ndarray | None = None) -> float:
    """World ENU yaw (deg) -> PX4 local NED yaw (deg, [-180, 180))."""
    return wrap_deg(90.0 - (float(yaw_world_deg) - _home_yaw_deg(T_world_home)))


def yaw_ned_to_world_deg(yaw_ned_deg: float, T_world_home: np.ndarray | None = None) -> float:
    """PX4 local NED yaw (deg) -> world ENU yaw (deg, [-180, 180))."""
    return wrap_deg(90.0 - float(yaw_ned_deg) + _home_yaw_deg(T_world_home))


def gripper_to_body(p_gripper_world, p_body_gripper=DEFAULT_P_BODY_GRIPPER) -> np.ndarray:
    """Body centre for a wanted gripper point (yaw 0, level: offset is a world vector)."""
    return np.asarray(p_gripper_world, float) - np.asarray(p_body_gripper, float)


def body_to_gripper(p_body_world, p_body_gripper=DEFAULT_P_BODY_GRIPPER) -> np.ndarray:
    return np.asarray(p_body_world, float) + np.asarray(p_body_gripper, float)


def home_pose(xyz=(0.0, 0.0, 0.0), yaw_deg: float = 0.0) -> np.ndarray:
    """T_world_home for a home at world xyz, its x axis yawed by yaw_deg about world z."""
    c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    T = np.eye(4)
    T[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    T[:3, 3] = xyz
    return T


def R_ned_frd(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """PX4's body FRD -> local NED rotation, Rz(yaw) @ Ry(pitch) @ Rx(roll)."""
    cr, sr, cp, sp = np.cos(roll_rad), np.sin(roll_rad), np.cos(pitch_rad), np.sin(pitch_rad)
    cy, sy = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array([[cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy],
                     [cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy],
                     [-sp, sr * cp, cr * cp]])


_R_ENU_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
_R_FRD_FLU = np.diag([1.0, -1.0, -1.0])


def T_world_body_flu(p_body_world, R_ned_frd_: np.ndarray) -> np.ndarray:
    """T_world_body (world ENU, body FLU) from the body's world position and PX4's FRD -> NED attitude."""
    T = np.eye(4)
    T[:3, :3] = _R_ENU_NED @ R_ned_frd_ @ _R_FRD_FLU
    T[:3, 3] = np.asarray(p_body_world, float)
    return T
