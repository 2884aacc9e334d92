"""Top-down placement trajectory for the gripper point.

Geometry: transit from the vehicle's current position to the approach pose h_offset above the
release point, avoiding the scene; vertical descent; release at z_P* + grasp offset + delta;
vertical retract. Collision model for transit: a vertical column around the gripper that covers
the hanging object (grasp offset below the gripper) and the vehicle body (body offset above it),
of radius body_radius + clearance, against the scene height map (see scene_model.py for why 2.5-D).

Path: the straight segment when it is free (the common case, and what any planner returns after
simplification); otherwise OMPL's RRTConnect plus path simplification.

What the scene camera has not seen (issue #21): the height map alone takes unobserved space for
free. When the scene model has visibility, the transit first looks for a path whose swept column
the camera saw free (a point behind a surface or in a depth hole is unseen; outside the image is
outside the view and not counted, as in the scene model). Only where no such path is found does it
fall back to the height-map path, and then it says how much of it crosses unseen space
(`Plan.unseen_transit_m`): the vehicle must fly that stretch slowly or look first. Timing: ruckig, jerk-limited
and time-optimal, rest to rest per straight segment with phase synchronisation (so each segment
stays a straight line, which is what makes the descent vertical).

Yaw (issue #23): when the refinement turned the object, the turn is a fourth ruckig axis of the
transit segments (each segment takes its share of the turn by length), so it is rate-, acceleration-
and jerk-limited and synchronised with the motion; the descent, release and climb keep the final yaw.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from ruckig import InputParameter, Result, Ruckig, Synchronization
from ruckig import Trajectory as RuckigTrajectory

from .errors import Status, StageFailure
from .scene_model import HeightMap
from .trajectory import Trajectory


@dataclass(frozen=True)
class PlanConfig:
    start_p_world: tuple[float, float, float] = (0.0, 0.0, 2.0)   # gripper at t=0 (hover at 2 m)
    h_offset_m: float = 0.5
    release_delta_m: float = 0.02
    release_dwell_s: float = 0.6
    grasp_offset_m: float | None = None   # gripper point above the object's base; None = object height (top grasp)
    body_offset_m: float = 0.35           # vehicle body above the gripper point
    body_radius_m: float = 0.25           # rotor disk radius
    clearance_m: float = 0.10             # transit clearance to the scene
    descent_clearance_m: float = 0.05     # body clearance at the release height
    # sideways margin from the rotor tips to the scene at the release: the executor's release gate
    # holds the gripper within 1 cm, PX4 SITL tracked the descent within 1.7 cm, plus a 1 cm cell
    body_margin_xy_m: float = 0.03
    v_max: float = 1.0                    # m/s
    a_max: float = 1.0                    # m/s^2
    j_max: float = 3.0                    # m/s^3
    v_descent: float = 0.25
    a_descent: float = 0.5
    sample_dt_s: float = 0.05
    planner_time_s: float = 0.5
    check_step_m: float = 0.02
    max_altitude_m: float = 10.0
    # yaw (issue #23): the gripper turns during the transit only, phase-synchronised with it
    yaw_rate_max_dps: float = 45.0
    yaw_acc_max_dps2: float = 90.0
    yaw_jerk_max_dps3: float = 270.0
    # after the climb, fly the transit back to where it started (the capture viewpoint), so the
    # vehicle's fixed camera can look at the placement; flown as part of the retract
    return_to_start: bool = False
    # the way back as gently as the executor flies the transit (stretched to 0.5 m/s: a/4, j/8): at
    # a_max the simulated vehicle overshot the viewpoint by 19 cm and was put on hold 11 cm past it
    v_return: float = 0.5                 # m/s
    a_return: float = 0.25                # m/s^2
    j_return: float = 0.4                 # m/s^3
    return_dwell_s: float = 1.5           # held at the start before the flight ends: the vehicle stops there,
                                          # not ~15 cm on where its lag carries it when the stream stops


@dataclass(frozen=True, eq=False)
class Plan:
    trajectory: Trajectory
    waypoints_world: np.ndarray     # (K, 3) geometric path: start, [via...], approach, release, retract
    approach_p_world: np.ndarray
    release_p_world: np.ndarray
    grasp_offset_m: float
    planner: str                    # "direct" or "ompl-rrtconnect"
    unseen_transit_m: float = 0.0   # length of the transit whose swept column the camera did not see free
    # where that is: (M, 2, 3) straight stretches [from, to] of the transit (drawn on the page and in 3D)
    unseen_spans_world: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 3)))
    returns_to_start: bool = False  # the retract flies the transit back to its start (PlanConfig.return_to_start)


class _Checker:
    def __init__(self, hmap: HeightMap, cfg: PlanConfig, grasp_offset_m: float):
        self.hmap, self.cfg = hmap, cfg
        self.r = cfg.body_radius_m + cfg.clearance_m
        self.below = grasp_offset_m + cfg.clearance_m

    def valid(self, p: np.ndarray) -> np.ndarray:
        """Column free at each point (K, 3)? Unobserved cells count as free."""
        p = np.atleast_2d(p)
        h = self.hmap.max_within(self.r, p[:, 0], p[:, 1])
        return np.isnan(h) | (p[:, 2] - self.below > h)

    def segment_valid(self, a: np.ndarray, b: np.ndarray) -> bool:
        n = max(2, int(np.ceil(np.linalg.norm(b - a) / self.cfg.check_step_m)) + 1)
        return bool(self.valid(a + (b - a) * np.linspace(0, 1, n)[:, None]).all())

    def min_free_z(self, x: float, y: float) -> float:
        h = self.hmap.max_within(self.r, np.array([x]), np.array([y]))[0]
        return -np.inf if np.isnan(h) else float(h + self.below)


class _SeenChecker(_Checker):
    """_Checker that also requires the swept column to be seen free: samples on its axis and its
    rim (8 directions) at the hanging object's bottom, the gripper and the body."""
    _RIM = np.array([[0.0, 0.0]] + [[np.cos(a), np.sin(a)] for a in np.arange(8) * np.pi / 4])

    def __init__(self, hmap: HeightMap, cfg: PlanConfig, grasp_offset_m: float):
        super().__init__(hmap, cfg, grasp_offset_m)
        self.dz = np.array([-grasp_offset_m, 0.0, cfg.body_offset_m])
        self.rim = self._RIM * cfg.body_radius_m

    def unseen(self, p: np.ndarray) -> np.ndarray:
        """Per point (K, 3): does its swept column reach space the camera did not see free?"""
        p = np.atleast_2d(p)
        q = np.empty((len(p), len(self.rim), len(self.dz), 3))
        q[..., 0] = p[:, None, None, 0] + self.rim[None, :, None, 0]
        q[..., 1] = p[:, None, None, 1] + self.rim[None, :, None, 1]
        q[..., 2] = p[:, None, None, 2] + self.dz[None, None, :]
        free, in_view = self.hmap.observed_free(q.reshape(-1, 3))
        return (in_view & ~free).reshape(len(p), -1).any(axis=1)

    def valid(self, p: np.ndarray) -> np.ndarray:
        return super().valid(p) & ~self.unseen(p)

    def unseen_length_m(self, pts: list[np.ndarray]) -> float:
        """Length of the polyline whose samples (check_step_m apart) are unseen."""
        total = 0.0
        for a, b in zip(pts[:-1], pts[1:]):
            L = float(np.linalg.norm(b - a))
            n = max(2, int(np.ceil(L / self.cfg.check_step_m)) + 1)
            u = self.unseen(a + (b - a) * np.linspace(0, 1, n)[:, None])
            total += L * float(np.mean(u))
        return total

    def unseen_spans(self, pts: list[np.ndarray]) -> np.ndarray:
        """(M, 2, 3): the runs of unseen samples along the polyline, each widened by half a sample
        step on both sides (a run of one sample is a stretch of one step, not a point)."""
        spans = []
        for a, b in zip(pts[:-1], pts[1:]):
            n = max(2, int(np.ceil(float(np.linalg.norm(b - a)) / self.cfg.check_step_m)) + 1)
            t = np.linspace(0, 1, n)
            u = self.unseen(a + (b - a) * t[:, None])
            edges = np.flatnonzero(np.diff(np.concatenate([[0], u.astype(np.int8), [0]])))
            half = 0.5 / (n - 1)
            for i, j in zip(edges[::2], edges[1::2] - 1):
                t0, t1 = max(0.0, t[i] - half), min(1.0, t[j] + half)
                spans.append([a + (b - a) * t0, a + (b - a) * t1])
        return np.array(spans, float).reshape(-1, 2, 3)


def plan_top_down(p_star_world: np.ndarray, object_height_m: float, hmap: HeightMap,
                  cfg: PlanConfig = PlanConfig(), start_p_world=None, yaw_deg: float | None = None,
                  start_yaw_deg: float | None = None) -> Plan:
    """yaw_deg: the gripper's world yaw at release (refinement); start_yaw_deg: at the start (the
    held yaw). Both None: no yaw in the trajectory."""
    p_star = np.asarray(p_star_world, float)
    start = np.asarray(cfg.start_p_world if start_p_world is None else start_p_world, float)
    if start.shape != (3,) or not np.all(np.isfinite(start)):
        raise StageFailure(Status.PLAN_FAILED, f"start position must be [x, y, z], got {start_p_world!r}")
    grasp = float(object_height_m if cfg.grasp_offset_m is None else cfg.grasp_offset_m)
    chk = _Checker(hmap, cfg, grasp)
    release = p_star + [0.0, 0.0, grasp + cfg.release_delta_m]

    # the body must clear everything around it at the lowest point of the descent
    body_z = release[2] + cfg.body_offset_m
    # (exact over the disk: the transit's pooled max_within reaches up to 12 cm farther, which refused
    # releases whose rotor tips cleared a monitor by 5 cm)
    reach = cfg.body_radius_m + cfg.body_margin_xy_m
    h_body = hmap.max_in_disk(reach, float(release[0]), float(release[1]))
    if not np.isnan(h_body) and body_z - cfg.descent_clearance_m < h_body:
        raise StageFailure(Status.PLAN_FAILED,
                           f"the vehicle body would come within {cfg.descent_clearance_m * 100:.0f} cm of the scene at the "
                           f"release height (surface at z={h_body:.2f} m within {reach:.2f} m: the rotor disk's "
                           f"{cfg.body_radius_m:.2f} m and a {cfg.body_margin_xy_m * 100:.0f} cm margin; body at "
                           f"z={body_z:.2f} m): pick a spot farther from tall objects or lengthen the arm")
    approach = release + [0.0, 0.0, cfg.h_offset_m]
    approach[2] = max(approach[2], chk.min_free_z(approach[0], approach[1]) + 0.01)
    if approach[2] > cfg.max_altitude_m:
        raise StageFailure(Status.PLAN_FAILED, f"the approach pose would be at {approach[2]:.1f} m, above the "
                                               f"{cfg.max_altitude_m:.0f} m ceiling")
    if not chk.valid(start)[0]:
        raise StageFailure(Status.PLAN_FAILED, f"the start position {np.round(start, 2).tolist()} is within "
                                               f"{cfg.clearance_m:.2f} m of the scene; move the vehicle up first")
    via, planner, unseen_m, spans = _transit(start, approach, chk, hmap, cfg, grasp)
    transit = [start, *via, approach]
    if yaw_deg is None:
        traj = _time_parametrize(transit, approach, release, cfg)
    else:
        y0 = float(yaw_deg if start_yaw_deg is None else start_yaw_deg)
        turn = (float(yaw_deg) - y0 + 180.0) % 360.0 - 180.0   # the shorter way round
        if abs(turn) < 1e-9:   # no turn: today's timing, the yaw held throughout
            traj = _time_parametrize(transit, approach, release, cfg)
            traj = replace(traj, yaw_deg=np.full(len(traj.t_s), y0))
        else:
            traj = _time_parametrize_yaw(transit, approach, release, cfg, y0, turn)
    back = transit[::-1][1:] if cfg.return_to_start else []
    return Plan(trajectory=traj, waypoints_world=np.array(transit + [release, approach] + back), approach_p_world=approach,
                release_p_world=release, grasp_offset_m=grasp, planner=planner, unseen_transit_m=unseen_m,
                unseen_spans_world=spans, returns_to_start=cfg.return_to_start)


def _transit(start: np.ndarray, approach: np.ndarray, chk: _Checker, hmap: HeightMap, cfg: PlanConfig,
             grasp: float) -> tuple[list[np.ndarray], str, float, np.ndarray]:
    """(via points, planner, unseen length, unseen spans): through space seen free when such a path
    is found, else the height-map path with the length and stretches of it that cross unseen space."""
    none = np.zeros((0, 2, 3))
    seen = _SeenChecker(hmap, cfg, grasp) if getattr(hmap, "has_visibility", False) else None
    if seen is not None and chk.valid(start)[0] and not seen.unseen(start)[0] and not seen.unseen(approach)[0]:
        if seen.segment_valid(start, approach):
            return [], "direct", 0.0, none
        try:
            return _ompl_path(start, approach, seen, hmap, cfg), "ompl-rrtconnect", 0.0, none
        except StageFailure:
            pass   # no path through seen-free space: the height map's path, and say how much is unseen
    if chk.segment_valid(start, approach):
        via, planner = [], "direct"
    else:
        via, planner = _ompl_path(start, approach, chk, hmap, cfg), "ompl-rrtconnect"
    if seen is None:
        return via, planner, 0.0, none
    path = [start, *via, approach]
    return via, planner, seen.unseen_length_m(path), seen.unseen_spans(path)


def _ompl_path(start: np.ndarray, goal: np.ndarray, chk: _Checker, hmap: HeightMap, cfg: PlanConfig) -> list[np.ndarray]:
    """Intermediate waypoints of an OMPL RRTConnect path (simplified), start and goal excluded."""
    from ompl import base as ob, geometric as og, util as ou  # imported only when needed

    ou.setLogLevel(ou.LogLevel.LOG_NONE) if hasattr(ou, "LogLevel") else None
    if hasattr(ou, "RNG"):
        ou.RNG.setSeed(1)
    x0, y0, x1, y1 = hmap.bounds_xy
    lo = np.minimum([x0, y0, 0.0], np.minimum(start, goal)) - 1.0
    hi = np.maximum([x1, y1, cfg.max_altitude_m], np.maximum(start, goal)) + 1.0
    hi[2] = min(hi[2], cfg.max_altitude_m)
    lo[2] = max(0.0, lo[2])
    space = ob.RealVectorStateSpace(3)
    bounds = ob.RealVectorBounds(3)
    for i in range(3):
        bounds.setLow(i, float(lo[i]))
        bounds.setHigh(i, float(hi[i]))
    space.setBounds(bounds)
    ss = og.SimpleSetup(space)
    ss.setStateValidityChecker(lambda s: bool(chk.valid(np.array([s[0], s[1], s[2]]))[0]))
    si = ss.getSpaceInformation()
    si.setStateValidityCheckingResolution(float(cfg.check_step_m / np.linalg.norm(hi - lo)))
    a, b = space.allocState(), space.allocState()
    for i in range(3):
        a[i], b[i] = float(start[i]), float(goal[i])
    ss.setStartAndGoalStates(a, b)
    ss.setPlanner(og.RRTConnect(si))
    solved = ss.solve(cfg.planner_time_s)
    if not ss.haveExactSolutionPath():
        raise StageFailure(Status.PLAN_FAILED, f"no collision-free path from the vehicle to the approach pose found in "
                                               f"{cfg.planner_time_s:.1f} s ({solved}); clear the way or raise the start")
    ss.simplifySolution(cfg.planner_time_s)
    path = ss.getSolutionPath()
    pts = [np.array([path.getState(i)[k] for k in range(3)]) for i in range(path.getStateCount())]
    for p, q in zip(pts[:-1], pts[1:]):  # the simplifier keeps validity; check with our step anyway
        if not chk.segment_valid(p, q):
            raise StageFailure(Status.PLAN_FAILED, "the simplified path clips the scene; retry with more clearance")
    return pts[1:-1]


def _segment(otg: Ruckig, a: np.ndarray, b: np.ndarray, v: float, acc: float, jerk: float) -> RuckigTrajectory:
    inp = InputParameter(3)
    inp.current_position, inp.target_position = a.tolist(), b.tolist()
    inp.current_velocity = inp.current_acceleration = [0.0, 0.0, 0.0]
    inp.target_velocity = inp.target_acceleration = [0.0, 0.0, 0.0]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [v] * 3, [acc] * 3, [jerk] * 3
    inp.synchronization = Synchronization.Phase
    tr = RuckigTrajectory(3)
    res = otg.calculate(inp, tr)
    if res not in (Result.Working, Result.Finished):
        raise StageFailure(Status.PLAN_FAILED, f"time parametrisation failed ({res})")
    return tr


def _time_parametrize(transit: list[np.ndarray], approach: np.ndarray, release: np.ndarray,
                      cfg: PlanConfig) -> Trajectory:
    otg = Ruckig(3)
    pieces: list[tuple[str, np.ndarray, np.ndarray, float | RuckigTrajectory]] = []
    for a, b in zip(transit[:-1], transit[1:]):
        if np.linalg.norm(b - a) > 1e-4:
            pieces.append(("transit", a, b, _segment(otg, a, b, cfg.v_max, cfg.a_max, cfg.j_max)))
    pieces.append(("descent", approach, release, _segment(otg, approach, release, cfg.v_descent, cfg.a_descent, cfg.j_max)))
    pieces.append(("release", release, release, cfg.release_dwell_s))
    pieces.append(("retract", release, approach, _segment(otg, release, approach, cfg.v_descent, cfg.a_descent, cfg.j_max)))
    if cfg.return_to_start:   # the transit's path backwards: it was checked free on the way in
        for a, b in zip(transit[::-1][:-1], transit[::-1][1:]):
            if np.linalg.norm(b - a) > 1e-4:
                pieces.append(("retract", a, b, _segment(otg, a, b, min(cfg.v_max, cfg.v_return),
                                                               min(cfg.a_max, cfg.a_return), min(cfg.j_max, cfg.j_return))))
        pieces.append(("retract", transit[0], transit[0], cfg.return_dwell_s))

    ts, ps, vs, phs = [], [], [], []
    t0, t_release = 0.0, None
    dt = cfg.sample_dt_s
    for phase, a, b, seg in pieces:
        dur = seg if isinstance(seg, float) else seg.duration
        if phase == "release":
            t_release = t0
        n = max(1, int(np.ceil(dur / dt)))
        for k in range(n):  # the segment's end is the next one's start; the last end is added below
            t = min(k * dt, dur)
            if isinstance(seg, float):
                p, v = a, np.zeros(3)
            else:
                p, v, _ = seg.at_time(t)
            ts.append(t0 + t)
            ps.append(np.asarray(p, float))
            vs.append(np.asarray(v, float))
            phs.append(phase)
        t0 += dur
    ts.append(t0)
    ps.append((transit[0] if cfg.return_to_start else approach).copy())
    vs.append(np.zeros(3))
    phs.append("retract")
    return Trajectory(t_s=np.array(ts), p_world=np.array(ps), v_world=np.array(vs), phase=tuple(phs),
                      t_release_s=float(t_release), release_p_world=release.copy(),
                      limits={"v_max": cfg.v_max, "a_max": cfg.a_max, "j_max": cfg.j_max,
                              "v_descent": cfg.v_descent, "a_descent": cfg.a_descent})


def _segment4(otg: Ruckig, a: np.ndarray, b: np.ndarray, v: float, acc: float, jerk: float,
              cfg: PlanConfig) -> RuckigTrajectory:
    """A straight segment with a yaw change (fourth axis, degrees), phase-synchronised."""
    inp = InputParameter(4)
    inp.current_position, inp.target_position = a.tolist(), b.tolist()
    inp.current_velocity = inp.current_acceleration = [0.0] * 4
    inp.target_velocity = inp.target_acceleration = [0.0] * 4
    inp.max_velocity = [v] * 3 + [cfg.yaw_rate_max_dps]
    inp.max_acceleration = [acc] * 3 + [cfg.yaw_acc_max_dps2]
    inp.max_jerk = [jerk] * 3 + [cfg.yaw_jerk_max_dps3]
    inp.synchronization = Synchronization.Phase
    tr = RuckigTrajectory(4)
    res = otg.calculate(inp, tr)
    if res not in (Result.Working, Result.Finished):
        raise StageFailure(Status.PLAN_FAILED, f"time parametrisation with yaw failed ({res})")
    return tr


def _time_parametrize_yaw(transit: list[np.ndarray], approach: np.ndarray, release: np.ndarray, cfg: PlanConfig,
                          yaw0_deg: float, turn_deg: float) -> Trajectory:
    """_time_parametrize with the gripper's yaw: the turn spread over the transit segments by length
    (an in-place turn when there is no transit), then constant through descent, release and climb.
    With return_to_start the way back turns the yaw back as well: the vehicle's fixed camera then
    looks from the viewpoint as it did when it captured the scene."""
    otg = Ruckig(4)
    y_end = yaw0_deg + turn_deg

    def turning(segs, y_from, turn, v, acc, jerk, phase):
        segs = [(a, b) for a, b in segs if np.linalg.norm(b - a) > 1e-4]
        if not segs:
            return []
        lengths = np.array([np.linalg.norm(b - a) for a, b in segs])
        out, y = [], y_from
        for (a, b), share in zip(segs, lengths / lengths.sum()):
            y1 = y + turn * share
            out.append((phase, _segment4(otg, np.append(a, y), np.append(b, y1), v, acc, jerk, cfg), None, None))
            y = y1
        return out

    pieces = turning(list(zip(transit[:-1], transit[1:])), yaw0_deg, turn_deg, cfg.v_max, cfg.a_max, cfg.j_max, "transit") \
        or [("transit", _segment4(otg, np.append(approach, yaw0_deg), np.append(approach, y_end), cfg.v_max, cfg.a_max,
                                  cfg.j_max, cfg), None, None)]   # no transit: an in-place turn
    a3 = Ruckig(3)
    pieces.append(("descent", _segment(a3, approach, release, cfg.v_descent, cfg.a_descent, cfg.j_max), None, y_end))
    pieces.append(("release", cfg.release_dwell_s, release, y_end))
    pieces.append(("retract", _segment(a3, release, approach, cfg.v_descent, cfg.a_descent, cfg.j_max), None, y_end))
    end_p, end_yaw = approach, y_end
    if cfg.return_to_start:   # the transit backwards (checked free on the way in), turning back
        back = list(zip(transit[::-1][:-1], transit[::-1][1:]))
        pieces += turning(back, y_end, -turn_deg, min(cfg.v_max, cfg.v_return), min(cfg.a_max, cfg.a_return),
                          min(cfg.j_max, cfg.j_return), "retract")
        pieces.append(("retract", cfg.return_dwell_s, transit[0], yaw0_deg))
        end_p, end_yaw = transit[0], yaw0_deg
    return _sampled_yaw(pieces, release, end_p, end_yaw, cfg)


def _sampled_yaw(pieces, release: np.ndarray, end_p, end_yaw: float, cfg: PlanConfig) -> Trajectory:
    """Samples every sample_dt_s of (phase, ruckig segment or dwell seconds, dwell point, held yaw) pieces."""
    ts, ps, vs, ys, phs = [], [], [], [], []
    t0, t_release, dt = 0.0, 0.0, cfg.sample_dt_s
    for phase, seg, p_hold, yaw_hold in pieces:
        dur = seg if isinstance(seg, float) else seg.duration
        if phase == "release":
            t_release = t0
        for k in range(max(1, int(np.ceil(dur / dt)))):
            t = min(k * dt, dur)
            if isinstance(seg, float):
                p, v, yaw = p_hold, np.zeros(3), yaw_hold
            else:
                q, qd, _ = seg.at_time(t)
                p, v = np.asarray(q[:3], float), np.asarray(qd[:3], float)
                yaw = float(q[3]) if len(q) == 4 else yaw_hold
            ts.append(t0 + t)
            ps.append(np.asarray(p, float))
            vs.append(np.asarray(v, float))
            ys.append(yaw)
            phs.append(phase)
        t0 += dur
    ts.append(t0)
    ps.append(np.asarray(end_p, float).copy())
    vs.append(np.zeros(3))
    ys.append(end_yaw)
    phs.append("retract")
    return Trajectory(t_s=np.array(ts), p_world=np.array(ps), v_world=np.array(vs), phase=tuple(phs),
                      t_release_s=float(t_release), release_p_world=release.copy(),
                      limits={"v_max": cfg.v_max, "a_max": cfg.a_max, "j_max": cfg.j_max, "v_descent": cfg.v_descent,
                              "a_descent": cfg.a_descent, "yaw_rate_max_dps": cfg.yaw_rate_max_dps,
                              "yaw_acc_max_dps2": cfg.yaw_acc_max_dps2, "yaw_jerk_max_dps3": cfg.yaw_jerk_max_dps3},
                      yaw_deg=np.array(ys))



def straight_segment(a_world, b_world, v: float, acc: float, jerk: float, dt_s: float = 0.05,
                     yaw_from_deg: float | None = None, yaw_to_deg: float | None = None, cfg: PlanConfig | None = None):
    """A rest-to-rest straight line, jerk-limited by ruckig as the transit is, the limits on the
    path's own speed (arc length s, not per axis: a diagonal is no faster), with a yaw change as a
    second phase-synchronised axis turning the short way when both yaws are given; sampled every
    dt_s. Returns t_s (N,), p (N,3), v (N,3), yaw_deg (N,) or None."""
    a, b = np.asarray(a_world, float), np.asarray(b_world, float)
    d = float(np.linalg.norm(b - a))
    u = (b - a) / d if d > 1e-9 else np.zeros(3)
    turn = yaw_from_deg is not None and yaw_to_deg is not None
    cfg = cfg or PlanConfig()
    n_ax = 2 if turn else 1
    inp = InputParameter(n_ax)
    y0 = float(yaw_from_deg) if turn else 0.0
    y1 = y0 + (float(yaw_to_deg) - y0 + 180.0) % 360.0 - 180.0 if turn else 0.0
    inp.current_position, inp.target_position = [0.0, y0][:n_ax], [d, y1][:n_ax]
    inp.current_velocity = inp.current_acceleration = [0.0] * n_ax
    inp.target_velocity = inp.target_acceleration = [0.0] * n_ax
    inp.max_velocity = [v, cfg.yaw_rate_max_dps][:n_ax]
    inp.max_acceleration = [acc, cfg.yaw_acc_max_dps2][:n_ax]
    inp.max_jerk = [jerk, cfg.yaw_jerk_max_dps3][:n_ax]
    inp.synchronization = Synchronization.Phase
    seg = RuckigTrajectory(n_ax)
    res = Ruckig(n_ax).calculate(inp, seg)
    if res not in (Result.Working, Result.Finished):
        raise StageFailure(Status.PLAN_FAILED, f"time parametrisation of the move failed ({res})")
    n = max(1, int(np.ceil(seg.duration / dt_s)))
    t = np.arange(n + 1) * dt_s
    t[-1] = max(seg.duration, dt_s)   # a zero-length move still has two distinct sample times
    q = [seg.at_time(float(min(tk, seg.duration))) for tk in t]
    p = a + np.array([x[0][0] for x in q])[:, None] * u
    vel = np.array([x[1][0] for x in q])[:, None] * u
    p[-1], vel[-1] = b, 0.0
    yaw = np.array([float(x[0][1]) for x in q]) if turn else None
    return t, p, vel, yaw
