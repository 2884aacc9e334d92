"""A move to a viewpoint as a mission (kind "move"): [takeoff if landed] + a jerk-limited straight
line (the transit's ruckig segment) + a dwell at the target. No descent, no release: its only gate
is the settle at the end. Pure; no I/O."""
from __future__ import annotations

import numpy as np

from pipeline.plan import PlanConfig, straight_segment

from .mission import Mission, straight_move

# as gently as the plan's way back to its viewpoint (PlanConfig v/a/j_return): the simulated
# vehicle tracked these without overshooting its target
_CFG = PlanConfig()
DWELL_S = 1.5   # held at the target before the flight ends: it stops there, not where its lag carries it


def move_mission(p_from_body_world, p_to_body_world, landed: bool, *, p_body_gripper, yaw_from_world_deg: float | None = None,
                 yaw_to_world_deg: float | None = None, move_speed_m_s: float = 0.5, move_accel_m_s2: float = 0.5,
                 dt_s: float = 0.05) -> Mission:
    """The vehicle body from where it is to the target. Without a target yaw it keeps its heading
    (yaw_from); without a known heading either, the mission has no yaw (PX4's yaw 0)."""
    cur = np.asarray(p_from_body_world, float)
    goal = np.asarray(p_to_body_world, float)
    ts, ps, vs, phs = [], [], [], []

    def add(t, p, v, phase):
        skip = 1 if ts else 0
        t0 = float(ts[-1][-1]) if ts else 0.0
        ts.append(np.asarray(t)[skip:] + t0)
        ps.append(p[skip:])
        vs.append(v[skip:])
        phs.extend([phase] * (len(t) - skip))

    if landed:
        top = np.array([cur[0], cur[1], goal[2]])
        add(*straight_move(cur, top, move_speed_m_s, move_accel_m_s2, dt_s), "takeoff")
        cur = top
    y_to = yaw_to_world_deg if yaw_to_world_deg is not None else yaw_from_world_deg
    t, p, v, yaw = straight_segment(cur, goal, min(move_speed_m_s, _CFG.v_return), min(move_accel_m_s2, _CFG.a_return),
                                    _CFG.j_return, dt_s, yaw_from_world_deg, y_to)
    n_before = sum(len(x) for x in ts)
    add(t, p, v, "move")
    add(np.array([0.0, DWELL_S]), np.stack([goal, goal]), np.zeros((2, 3)), "move")
    t_all = np.concatenate(ts)
    yaw_all = None
    if yaw is not None:
        # the heading before the line (takeoff) is the start yaw; after it, the target yaw
        yaw_all = np.concatenate([np.full(n_before, yaw[0]), yaw[(1 if n_before else 0):], [yaw[-1]]])
    off = np.asarray(p_body_gripper, float)
    return Mission(t_s=t_all, p_body_world=np.concatenate(ps), v_world=np.concatenate(vs), phase=tuple(phs),
                   t_release_s=float(t_all[-1]), release_p_world=goal + off, p_body_gripper=off,
                   yaw_world_deg=yaw_all, release_yaw_world_deg=None if yaw is None else float(yaw[-1]), kind="move")
