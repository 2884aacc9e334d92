"""A minimal top-down placement plan for demos, tests and the setpoint benchmark.

Not the planner (that is pipeline/plan.py, with obstacle avoidance and jerk limits): straight
trapezoidal segments start -> approach (h_offset above the release point) -> descent -> dwell ->
retract, in the PLAN.json trajectory format. Pure.
"""
from __future__ import annotations

import numpy as np

from pipeline.trajectory import Trajectory

from .mission import straight_move


def simple_placement_plan(p_star_world, start_world=(0.0, 0.0, 2.0), h_offset_m: float = 0.4,
                          delta_m: float = 0.05, v_transit_m_s: float = 0.6, v_descent_m_s: float = 0.25,
                          a_max_m_s2: float = 0.6, dwell_s: float = 0.5) -> Trajectory:
    p_star = np.asarray(p_star_world, float)
    p_release = p_star + [0.0, 0.0, delta_m]
    p_approach = p_release + [0.0, 0.0, h_offset_m]
    segs = [("transit", straight_move(start_world, p_approach, v_transit_m_s, a_max_m_s2)),
            ("descent", straight_move(p_approach, p_release, v_descent_m_s, a_max_m_s2)),
            ("release", (np.array([0.0, dwell_s]), np.stack([p_release, p_release]), np.zeros((2, 3)))),
            ("retract", straight_move(p_release, p_approach, v_descent_m_s, a_max_m_s2))]
    ts, ps, vs, phs = [], [], [], []
    t_end = 0.0
    t_release = 0.0
    for name, (t, p, v) in segs:
        skip = 1 if ts else 0
        if name == "release":
            t_release = t_end
            phs[-1] = "release"  # the sample at the release instant belongs to the release phase
        ts.append(t[skip:] + t_end)
        ps.append(p[skip:])
        vs.append(v[skip:])
        phs += [name] * (len(t) - skip)
        t_end = float(ts[-1][-1])
    return Trajectory(t_s=np.concatenate(ts), p_world=np.concatenate(ps), v_world=np.concatenate(vs),
                      phase=tuple(phs), t_release_s=t_release, release_p_world=p_release,
                      limits={"v_max_m_s": v_transit_m_s, "a_max_m_s2": a_max_m_s2})


def plan_document(p_star_world, **kw) -> dict:
    """A PLAN.json-shaped document (as `place --json` prints) around simple_placement_plan."""
    traj = simple_placement_plan(p_star_world, **kw)
    return {"status": "ok", "p_star_world": [float(x) for x in p_star_world], **traj.plan_json()}
