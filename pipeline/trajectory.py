"""The time-parametrized top-down placement trajectory (the contract between plan.py and vehicle/).

All positions are of the *gripper point* in the world frame (z-up, metres). The vehicle converts
them to body setpoints (body->gripper offset) and to PX4 local NED; nothing here knows about NED.

Phases, in order: transit (current position -> approach pose h_offset above the release point),
descent (vertical), release (dwell at the release point; the gripper opens at t_release_s),
retract (vertical climb).

Yaw (issue #23): `yaw_deg`, when the plan turns the object, is the gripper's world (ENU, about +z,
0 = world x) yaw per sample in degrees, continuous (not wrapped, so samples interpolate); it changes
during the transit only. None: the plan says nothing about yaw (the vehicle keeps PX4 yaw 0).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import InputError

PHASES = ("transit", "descent", "release", "retract")


@dataclass(frozen=True, eq=False)
class Trajectory:
    t_s: np.ndarray          # (N,) strictly increasing, starts at 0
    p_world: np.ndarray      # (N, 3) gripper position
    v_world: np.ndarray      # (N, 3) velocity feed-forward
    phase: tuple[str, ...]   # (N,) one of PHASES
    t_release_s: float       # the instant the gripper opens
    release_p_world: np.ndarray  # (3,) gripper position at release
    limits: dict[str, float] = field(default_factory=dict)  # v/a/j limits used (m/s, m/s^2, m/s^3)
    yaw_deg: np.ndarray | None = None  # (N,) gripper world yaw, deg, continuous; None = not planned

    def __post_init__(self) -> None:
        t = np.asarray(self.t_s, float)
        p = np.asarray(self.p_world, float)
        v = np.asarray(self.v_world, float)
        n = len(t)
        if n < 2:
            raise InputError("trajectory", "needs at least two samples")
        if p.shape != (n, 3) or v.shape != (n, 3) or len(self.phase) != n:
            raise InputError("trajectory", "t_s, p_world, v_world and phase must have the same length")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(p)) and np.all(np.isfinite(v))):
            raise InputError("trajectory", "contains NaN or infinity")
        if np.any(np.diff(t) <= 0):
            raise InputError("trajectory.t_s", "must be strictly increasing")
        bad = sorted(set(self.phase) - set(PHASES))
        if bad:
            raise InputError("trajectory.phase", f"unknown phase(s) {bad}; expected {list(PHASES)}")
        rp = np.asarray(self.release_p_world, float)
        if rp.shape != (3,) or not np.all(np.isfinite(rp)):
            raise InputError("release_p_world", "must be [x, y, z]")
        if not (t[0] <= self.t_release_s <= t[-1]):
            raise InputError("t_release_s", f"{self.t_release_s} lies outside the trajectory [{t[0]}, {t[-1]}]")
        for name, arr in (("t_s", t), ("p_world", p), ("v_world", v), ("release_p_world", rp)):
            object.__setattr__(self, name, arr)
        if self.yaw_deg is not None:
            y = np.asarray(self.yaw_deg, float)
            if y.shape != (n,) or not np.all(np.isfinite(y)):
                raise InputError("trajectory.yaw_deg", "must be one finite number per sample (or absent on every sample)")
            object.__setattr__(self, "yaw_deg", y)
        object.__setattr__(self, "phase", tuple(self.phase))

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0])

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, str]:
        """Position, velocity and phase at time t (linear interpolation between samples, clamped)."""
        ts = self.t_s
        t = float(np.clip(t, ts[0], ts[-1]))
        i = int(np.searchsorted(ts, t, side="right") - 1)
        i = min(max(i, 0), len(ts) - 2)
        a = (t - ts[i]) / (ts[i + 1] - ts[i])
        p = (1 - a) * self.p_world[i] + a * self.p_world[i + 1]
        v = (1 - a) * self.v_world[i] + a * self.v_world[i + 1]
        return p, v, self.phase[i if a < 1.0 else i + 1]

    def yaw_at(self, t: float) -> float | None:
        """Gripper world yaw (deg) at time t (linear between samples, clamped); None when not planned."""
        if self.yaw_deg is None:
            return None
        return float(np.interp(float(t), self.t_s, self.yaw_deg))

    @property
    def release_yaw_deg(self) -> float | None:
        return self.yaw_at(self.t_release_s)

    def to_json(self) -> list[dict[str, Any]]:
        out = [{"t_s": round(float(t), 4), "p_world": [round(float(x), 5) for x in p],
                "v_world": [round(float(x), 5) for x in v], "phase": ph}
               for t, p, v, ph in zip(self.t_s, self.p_world, self.v_world, self.phase)]
        if self.yaw_deg is not None:
            for d, y in zip(out, self.yaw_deg):
                d["yaw_deg"] = round(float(y), 4)
        return out

    def plan_json(self) -> dict[str, Any]:
        """The trajectory fields of a PLAN.json (what `place --json` prints)."""
        doc = {"trajectory": self.to_json(), "t_release_s": round(float(self.t_release_s), 4),
               "release_p_world": [round(float(x), 5) for x in self.release_p_world],
               "limits": dict(self.limits)}
        if self.yaw_deg is not None:
            doc["release_yaw_deg"] = round(float(self.release_yaw_deg), 4)
        return doc

    @classmethod
    def from_plan_json(cls, doc: dict[str, Any]) -> "Trajectory":
        """Parse the trajectory out of a PLAN.json document, validating it."""
        if not isinstance(doc, dict):
            raise InputError("plan", "must be a JSON object")
        pts = doc.get("trajectory")
        if not isinstance(pts, list) or len(pts) < 2:
            raise InputError("trajectory", "must be a list of at least two {t_s, p_world, phase} points")
        try:
            t = [float(p["t_s"]) for p in pts]
            pw = [[float(x) for x in p["p_world"]] for p in pts]
            vw = [[float(x) for x in p.get("v_world", [0.0, 0.0, 0.0])] for p in pts]
            ph = [str(p["phase"]) for p in pts]
            has_yaw = [("yaw_deg" in p) for p in pts]
            yaw = [float(p["yaw_deg"]) for p in pts] if all(has_yaw) else None
        except (KeyError, TypeError, ValueError) as e:
            raise InputError("trajectory", f"a point is malformed ({e!r}); each needs t_s, p_world [x,y,z], phase") from None
        if any(len(x) != 3 for x in pw + vw):
            raise InputError("trajectory", "p_world and v_world must have three components")
        if yaw is None and any(has_yaw):
            raise InputError("trajectory.yaw_deg", "is on some samples only: give it on every sample or on none")
        if "release_p_world" in doc:
            rp = doc["release_p_world"]
        else:
            rel = [i for i, x in enumerate(ph) if x == "release"]
            if not rel:
                raise InputError("trajectory", "has no release phase and no release_p_world")
            rp = pw[rel[0]]
        t_rel = doc.get("t_release_s")
        if t_rel is None:
            rel = [i for i, x in enumerate(ph) if x == "release"]
            if not rel:
                raise InputError("t_release_s", "is missing and the trajectory has no release phase")
            t_rel = t[rel[0]]
        try:
            rp = [float(x) for x in rp]
            t_rel = float(t_rel)
        except (TypeError, ValueError):
            raise InputError("release_p_world", "must be [x, y, z] and t_release_s a number") from None
        return cls(t_s=np.array(t), p_world=np.array(pw), v_world=np.array(vw), phase=tuple(ph),
                   t_release_s=t_rel, release_p_world=np.array(rp), limits=dict(doc.get("limits") or {}),
                   yaw_deg=None if yaw is None else np.array(yaw))
