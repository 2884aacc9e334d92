"""A job's flight as the console records it: the flown gripper path and the release instant from
the executor's telemetry, and the outcome stored with the execution (release error, the flight's
files, and with the simulated vehicle where its drop model puts the object)."""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import artefacts
from .scenes import SceneLibrary

START_PHASES = ("transit", "approach", "takeoff")   # the flight's clock starts at the first of these


@dataclass
class FlightRecord:
    t0: float | None = None                                 # executor time of the first moving phase
    flown: list[list[float]] = field(default_factory=list)  # [t_s, x, y, z] of the gripper, from t0
    t_release: float | None = None                          # release instant, from t0

    def on_event(self, d: dict[str, Any]) -> None:
        kind = d["kind"]
        if kind == "phase" and d.get("phase") in START_PHASES and self.t0 is None:
            self.t0 = d["t_s"]
        elif kind == "position" and self.t0 is not None:
            self.flown.append([round(d["t_s"] - self.t0, 3), *d["p_gripper_world"]])
        elif kind == "release" and self.t0 is not None:
            self.t_release = d["t_s"] - self.t0


def _r(a, nd: int = 5):
    return None if a is None else [round(float(x), nd) for x in a]


def outcome(job: dict[str, Any], res: dict | None, record: FlightRecord, job_dir: Path, scenes: SceneLibrary,
            simulated_drop: bool) -> dict[str, Any]:
    """The execution's outcome (CPU and files: call it off the loop). `res` is the executor's
    result as JSON, None when the flight ended without one."""
    out: dict[str, Any] = {"release_error_m": None, "release_p_world": None, "rest_p_world": None,
                           "rest_error_m": None, "simulated": simulated_drop}
    plan = job.get("result") or {}
    if record.flown:
        (job_dir / "flight.json").write_text(json.dumps({"t_release_s": record.t_release, "flown": record.flown}))
        (job_dir / "height.svg").write_text(artefacts.height_plot_svg(plan.get("trajectory") or [],
                                                                      [[x[0], x[3]] for x in record.flown],
                                                                      plan.get("t_release_s"), record.t_release))
        out["height_plot"] = f"/api/v1/jobs/{job['id']}/artefacts/height.svg"
    if res is None:
        return out
    out["release_error_m"] = res.get("release_error_m")
    out["release_p_world"] = res.get("release_p_world")
    if simulated_drop and res.get("release_p_world") is not None:
        out.update(_simulated_rest(scenes, job["scene_id"], plan, res["release_p_world"]))
    return out


def _simulated_rest(scenes: SceneLibrary, scene_id: str, plan: dict[str, Any], release_p_world) -> dict[str, Any]:
    """Where the simulated vehicle's drop model puts the object: the same GroundModel the
    sim-vehicle uses, on this job's scene."""
    from vehicle.sim.outcome import GroundModel, drop
    task = scenes.task(scene_id)
    og = plan.get("object") or {}
    grasp = (plan.get("plan") or {}).get("grasp_offset_m", og.get("height_m", 0.0)) or 0.0
    p_rel = np.asarray(release_p_world, float) - np.array([0.0, 0.0, grasp])
    rest = drop(GroundModel.from_frame(task.scene), p_rel)
    out: dict[str, Any] = {"rest_p_world": _r(rest, 4)}
    if plan.get("p_star_world") is not None:
        out["rest_error_m"] = round(float(np.linalg.norm(rest - np.asarray(plan["p_star_world"]))), 4)
    return out
