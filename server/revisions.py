"""Plan revisions: one run of ground .. plan from a pixel or a localization, the revision's
document (the PLAN.json the API serves), its files on disk, and the job fields it sets.

A revision is made on the CPU pool (never on the event loop) and stored before the job moves, so
a job in `awaiting_confirmation` always has the revision its confirm names."""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np

from pipeline.localize.base import LocalizationResult
from pipeline.place import STAGES, PlaceConfig, config_for_task, place
from pipeline.plan import PlanConfig

from . import artefacts
from .scenes import SceneLibrary

BY_LOCALIZER = {"via": "localizer", "session": None}
PLAN_OPTIONS = ("h_offset_m", "release_delta_m", "clearance_m")


def place_config(opts: dict[str, Any]) -> PlaceConfig:
    """The pipeline's configuration for a job's `options` (unset ones keep the defaults)."""
    kw = {k: float(opts[k]) for k in PLAN_OPTIONS if opts.get(k) is not None}
    # verification needs the camera back where it looked from (server/verify.py)
    kw["return_to_start"] = bool(opts.get("return_to_viewpoint") or False)
    cfg = PlaceConfig(plan=replace(PlanConfig(), **kw))
    if opts.get("object_size_m") is not None:
        cfg = replace(cfg, default_object_size_m=tuple(float(x) for x in opts["object_size_m"]))
    return cfg


@dataclass
class RevisionRequest:
    """What a new revision starts from: a pixel (a click, a replayed pixel) or a localization."""
    source: str                                   # the localizer's name, "click", "replay of <job>"
    pixel: list[float] | None = None
    localization: LocalizationResult | None = None
    localize_ms: float | None = None
    made_by: dict[str, Any] = field(default_factory=lambda: dict(BY_LOCALIZER))

    @property
    def who(self) -> str:
        by = self.made_by
        return by["via"] + (f" session {by['session']}" if by.get("session") else "")


def make_revision(scenes: SceneLibrary, scene_id: str, options: dict[str, Any], req: RevisionRequest,
                  start_p_world, rev_dir: Path, on_stage: Callable[[str, float], None]):
    """Run the placement and write the revision's files (CPU-bound: call it on the CPU pool).
    Returns (PlacementResult, its JSON document). Raises the pipeline's InputError on bad input."""
    task = scenes.task(scene_id)
    cfg = config_for_task(task, place_config(options))   # the scene's own sensor model (task.json scene.sensor)
    sm = scenes.scene_model(scene_id, cfg.scene)
    og = scenes.object_geometry(scene_id, cfg.object)
    result = place(task.scene, task.object, pixel=req.pixel, localization=req.localization, config=cfg,
                   scene_model=sm, start_p_world=start_p_world, on_stage=on_stage, object_geom=og)
    doc = result.to_json()   # here too: the plan's JSON is CPU work
    if req.localize_ms is not None:
        doc["timings_ms"]["localize"] = round(req.localize_ms, 1)
    if req.localization is not None and req.localization.evidence.get("detection") is not None:
        doc["detection"] = req.localization.evidence["detection"]
    doc["scene_sensor"] = cfg.scene.sensor   # the depth sensor model the scene was read with
    doc["source"] = req.source
    doc["made_by"] = req.made_by
    if task.p_gt_world is not None and result.p_star_world is not None:
        doc["pe_cm"] = round(float(np.linalg.norm(result.p_star_world - task.p_gt_world) * 100), 3)
    write_files(rev_dir, result, doc)
    return result, doc


def write_files(rev_dir: Path, result, doc: dict[str, Any]) -> None:
    import json
    rev_dir.mkdir(parents=True, exist_ok=True)
    (rev_dir / "plan.json").write_text(json.dumps(doc))
    if doc.get("trajectory"):
        (rev_dir / "trajectory.csv").write_text(artefacts.trajectory_csv(doc["trajectory"]))
    og = result.object
    if og is not None and result.p_star_world is not None:
        p = og.p_world + og.translation_to(result.p_star_world)
        (rev_dir / "object_at_p_star.ply").write_bytes(artefacts.ply_bytes(p))
    if og is not None and result.p_init_world is not None:
        p = og.p_world + og.translation_to(result.p_init_world)
        (rev_dir / "object_at_x_init.ply").write_bytes(artefacts.ply_bytes(p))


def job_fields(result, doc: dict[str, Any]) -> dict[str, Any]:
    """What the job shows of its current revision (its status, points, per-stage timings, the plan)."""
    stages = {s: {"state": "done", "ms": round(doc["timings_ms"][s], 2)} for s in STAGES if s in doc["timings_ms"]}
    if result.stage is not None:
        stages[result.stage] = {"state": "failed", "ms": round(doc["timings_ms"].get(result.stage, 0.0), 2)}
    return {"status": doc["status"], "message": doc["message"], "stage": doc["stage"], "pixel": doc["pixel"],
            "p_init_world": doc["p_init_world"], "p_star_world": doc["p_star_world"], "stages": stages,
            "localization": doc.get("localization"), "result": doc}


def revision_event(revision: int, req: RevisionRequest, doc: dict[str, Any]) -> dict[str, Any]:
    return {"revision": revision, "source": req.source, "made_by": req.made_by, "status": doc["status"],
            "message": doc["message"], "pixel": doc["pixel"]}
