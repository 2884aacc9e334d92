"""A plan as plain arrays (what the 3D view draws), from a live PlacementResult or from the stored
artefacts, and the geometry the view derives from it."""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..phases import PHASES

if TYPE_CHECKING:
    from pipeline.place import PlacementResult


@dataclass
class PlanView:
    """A plan as plain arrays, built from a live PlacementResult or from stored artefacts."""

    job_id: str
    revision: int
    p_init_world: np.ndarray | None = None            # (3,)
    p_star_world: np.ndarray | None = None            # (3,)
    object_at_init_world: np.ndarray | None = None    # (N, 3) object cloud moved to X_init
    object_at_star_world: np.ndarray | None = None    # (N, 3) object cloud at P*
    trajectory_p_world: np.ndarray | None = None      # (M, 3) gripper positions
    trajectory_phase: list[str] | None = None         # (M,) 'transit'|'descent'|'release'|'retract'
    release_p_world: np.ndarray | None = None          # (3,)
    footprint_world: np.ndarray | None = None          # (K, 3) the object's outline at P*, at its yaw
    turn_deg: float = 0.0                              # the turn from the held yaw (refinement)
    unseen_spans_world: np.ndarray | None = None       # (K, 2, 3) transit stretches the camera did not see free
    status: str = "ok"                                 # the pipeline status (a label when not ok)
    message: str = ""

    def __post_init__(self) -> None:
        def point(a):
            if a is None:
                return None
            a = np.asarray(a, dtype=np.float64).reshape(-1)
            return a if a.shape == (3,) and np.all(np.isfinite(a)) else None

        def cloud(a):
            if a is None:
                return None
            a = np.asarray(a, dtype=np.float64).reshape(-1, 3)
            a = a[np.all(np.isfinite(a), axis=1)]
            return a if len(a) else None

        self.p_init_world = point(self.p_init_world)
        self.p_star_world = point(self.p_star_world)
        self.release_p_world = point(self.release_p_world)
        self.object_at_init_world = cloud(self.object_at_init_world)
        self.object_at_star_world = cloud(self.object_at_star_world)
        self.footprint_world = cloud(self.footprint_world)
        self.turn_deg = float(self.turn_deg) if np.isfinite(self.turn_deg) else 0.0
        if self.unseen_spans_world is not None:
            sp = np.asarray(self.unseen_spans_world, dtype=np.float64).reshape(-1, 2, 3)
            sp = sp[np.all(np.isfinite(sp), axis=(1, 2))]
            self.unseen_spans_world = sp if len(sp) else None
        if self.trajectory_p_world is not None:
            tp = np.asarray(self.trajectory_p_world, dtype=np.float64).reshape(-1, 3)
            if not np.all(np.isfinite(tp)):
                raise ValueError("trajectory_p_world contains NaN or infinity")
            self.trajectory_p_world = tp
        if self.trajectory_phase is not None:
            self.trajectory_phase = [str(p) for p in self.trajectory_phase]
        if (self.trajectory_p_world is None) != (self.trajectory_phase is None) or (
                self.trajectory_p_world is not None and len(self.trajectory_p_world) != len(self.trajectory_phase)):
            raise ValueError("trajectory_p_world and trajectory_phase must both be given, with the same length")

    @classmethod
    def from_result(cls, job_id: str, revision: int, result: "PlacementResult") -> "PlanView":
        obj, rf = result.object, result.refinement
        at_init = at_star = None
        if obj is not None and result.p_init_world is not None:
            at_init = obj.p_world + obj.translation_to(result.p_init_world)
            if rf is not None:
                at_star = rf.p_object_world    # moved and turned by refinement
        traj = result.plan.trajectory if result.plan is not None else None
        return cls(job_id=job_id, revision=int(revision), p_init_world=result.p_init_world,
                   p_star_world=result.p_star_world, object_at_init_world=at_init, object_at_star_world=at_star,
                   trajectory_p_world=None if traj is None else traj.p_world,
                   trajectory_phase=None if traj is None else list(traj.phase),
                   release_p_world=None if traj is None else traj.release_p_world,
                   footprint_world=None if rf is None else _outline(rf.p_object_world, result.p_star_world),
                   turn_deg=0.0 if rf is None else rf.turn_deg,
                   unseen_spans_world=None if result.plan is None else result.plan.unseen_spans_world,
                   status=str(result.status), message=result.message)

    @classmethod
    def from_json(cls, job_id: str, revision: int, plan_json: dict, object_p_world: np.ndarray | None = None) -> "PlanView":
        """From a stored `PlacementResult.to_json()` and the object cloud where it was observed (the
        object PLY), which X_init and the refinement offset move."""
        def vec(v):
            return None if v is None else np.asarray(v, float)

        p_init, p_star = vec(plan_json.get("p_init_world")), vec(plan_json.get("p_star_world"))
        x_init = vec((plan_json.get("object") or {}).get("x_init_m"))
        rf = plan_json.get("refinement") or {}
        offset, turn = vec(rf.get("offset_m")), float(rf.get("turn_deg") or 0.0)
        base = vec((plan_json.get("object") or {}).get("base_point_world"))
        at_init = at_star = None
        if object_p_world is not None and x_init is not None:
            at_init = np.asarray(object_p_world, float).reshape(-1, 3) + x_init
            if offset is not None:   # turned about the base point where it was put, then moved
                at_star = _turn_about(at_init, base + x_init, turn) + offset if base is not None else at_init + offset
        pts = plan_json.get("trajectory") or []
        tp = np.array([p["p_world"] for p in pts], float) if pts else None
        ph = [str(p["phase"]) for p in pts] if pts else None
        return cls(job_id=job_id, revision=int(revision), p_init_world=p_init, p_star_world=p_star,
                   object_at_init_world=at_init, object_at_star_world=at_star, trajectory_p_world=tp,
                   trajectory_phase=ph, release_p_world=vec(plan_json.get("release_p_world")),
                   footprint_world=vec(plan_json.get("footprint_world")), turn_deg=turn,
                   unseen_spans_world=vec((plan_json.get("plan") or {}).get("unseen_spans_world") or None),
                   status=str(plan_json.get("status", "ok")), message=str(plan_json.get("message", "")))


def _turn_about(p_world: np.ndarray, centre_world: np.ndarray, turn_deg: float) -> np.ndarray:
    if not turn_deg:
        return p_world
    c, s = np.cos(np.radians(turn_deg)), np.sin(np.radians(turn_deg))
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return (p_world - centre_world) @ R.T + centre_world


def _outline(p_object_world: np.ndarray, p_star_world) -> np.ndarray | None:
    from pipeline.objects import footprint_outline
    if p_star_world is None:
        return None
    return np.array(footprint_outline(p_object_world, float(p_star_world[2])))


def phase_segments(p_world: np.ndarray, phase: list[str]) -> dict[str, np.ndarray]:
    """Consecutive trajectory samples as (K, 2, 3) segments per phase (a segment takes the phase of
    its end sample, so each phase starts where the previous one ended: no gaps in the drawn path)."""
    p = np.asarray(p_world, np.float32)
    ph = np.asarray(phase)
    seg = np.stack([p[:-1], p[1:]], axis=1)
    out = {}
    for name in PHASES:
        sel = ph[1:] == name
        if np.any(sel):
            out[name] = seg[sel]
    return out


def plan_focus_points(view: PlanView, transit_reach_m: float = 0.5) -> np.ndarray:
    """What the first picture of a plan must show: P_init, P*, the release, descent and retract,
    and the transit's last transit_reach_m (its far start may run off the picture: zooming out
    shows it, while framing it all would shrink the placement to a few pixels)."""
    pts = [q for q in (view.p_init_world, view.p_star_world, view.release_p_world) if q is not None]
    if view.trajectory_p_world is not None:
        tp, ph = view.trajectory_p_world, np.asarray(view.trajectory_phase)
        pts += list(tp[ph != "transit"])
        anchor = view.p_star_world if view.p_star_world is not None else tp[-1]
        near = tp[(ph == "transit") & (np.linalg.norm(tp[:, :2] - anchor[:2], axis=1) <= transit_reach_m)]
        pts += list(near)
    return np.stack(pts) if pts else np.zeros((1, 3))
