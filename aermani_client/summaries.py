"""What an agent reads of a job: the state, what it may do next, the plan in a few numbers (P*,
how far refinement moved it and why, the release point, the duration), why it failed, the
flight's outcome, and the operator's answer - small enough for a model's context, with the
images as resource URIs."""
from __future__ import annotations

from typing import Any

from .models import Job

IMAGES = ("scene.png", "edit.png", "overlay.png")


def _r(v, nd: int = 3):
    return None if v is None else [round(float(x), nd) for x in v]


def image_uris(job_id: str) -> dict[str, str]:
    return {name.split(".")[0]: f"aermani://jobs/{job_id}/{name}" for name in IMAGES}


def plan_summary(result: dict[str, Any] | None) -> dict[str, Any] | None:
    if not result:
        return None
    plan, ref = result.get("plan") or {}, result.get("refinement") or {}
    rel, app = result.get("release_p_world"), plan.get("approach_p_world")
    moved = ref.get("offset_m")
    return {
        "status": result.get("status"),
        "p_star_world_m": _r(result.get("p_star_world")),
        "p_init_world_m": _r(result.get("p_init_world")),
        "refinement": None if not ref else {
            "moved_m": None if moved is None else round(sum(float(x) ** 2 for x in moved) ** 0.5, 4),
            "offset_m": _r(moved, 4), "why": ref.get("message"), "searched": ref.get("searched")},
        "release_p_world_m": _r(rel),
        "approach_height_m": None if rel is None or app is None else round(float(app[2]) - float(rel[2]), 3),
        "duration_s": plan.get("duration_s"),
        "planner": plan.get("planner"),
    }


def job_summary(job: Job) -> dict[str, Any]:
    """The job as an agent needs it (see the module's docstring)."""
    ex = job.execution.model_dump(mode="json") if job.execution is not None else {}
    res = ex.get("result") or {}
    out = {
        "job_id": job.id, "state": str(job.state), "allowed_actions": list(job.allowed_actions),
        "revision": job.revision, "scene_id": job.scene_id, "instruction": job.instruction,
        "status": job.status, "message": job.message, "pixel_uv": _r(job.pixel, 1),
        "plan": plan_summary(job.result),
        "images": image_uris(job.id),
    }
    if job.state == "failed" or (job.status not in (None, "ok") and job.state != "done"):
        out["why_failed"] = {"status": job.status, "stage": job.stage, "message": job.message,
                             "rescue": "override_point with a pixel (u, v) on the scene image makes a new plan"
                             if "override" in job.allowed_actions else None}
    if ex:
        oc = ex.get("outcome") or {}
        out["flight"] = {"revision": ex.get("revision"), "status": res.get("status"),
                         "release_error_m": res.get("release_error_m"), "rest_p_world_m": oc.get("rest_p_world"),
                         "rest_error_m": oc.get("rest_error_m")}
    if job.confirmation_request is not None:
        out["confirmation_request"] = job.confirmation_request.model_dump()
    if job.declined is not None:
        out["declined"] = job.declined.model_dump()
    return out
