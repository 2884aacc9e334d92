"""Checking a placement by looking: a capture just before the flight (from the viewpoint the plan
starts at and returns to), another after the retract, and pipeline/verify.py's comparison near
P*. The result is the execution's `verification`; both captures stay with the job as artefacts
(`verify-before.png`, `verify-after.png`), whatever was seen."""
from __future__ import annotations

import asyncio
import json
import logging
import time
from pathlib import Path
from typing import Any

import numpy as np

from . import artefacts
from .domain_errors import DomainError

log = logging.getLogger("aermani.console.verify")


def _not_checked(message: str) -> dict[str, Any]:
    return {"seen": False, "p_seen_world": None, "error_m": None, "message": message, "checked": False,
            "before": None, "images": {}, "ms": None}


def _keep(job_dir: Path, name: str, frame) -> None:
    """The capture as the operator sees it, and its depth and pose to check the check with."""
    from pipeline.task import write_depth
    artefacts.write_png(job_dir / f"{name}.png", frame.color)
    write_depth(job_dir / f"{name}-depth.png", frame.depth_m, 1000.0)
    (job_dir / f"{name}-pose.json").write_text(json.dumps({"T_world_cam": np.asarray(frame.T_world_cam).tolist(),
                                                           "intrinsics": frame.intrinsics.to_dict(), "depth_scale": 1000.0}))


async def before_flight(camera, job: dict[str, Any], job_dir: Path):
    """The pre-flight capture (a pipeline RGBDFrame) or None: no camera, or the plan does not come
    back to where it looked from (the check then compares with the job's scene)."""
    plan = (job.get("result") or {}).get("plan") or {}
    if camera is None or not camera.configured or not plan.get("returns_to_start"):
        return None
    try:
        _, cap = await asyncio.to_thread(camera.capture, "verify-before")
        await asyncio.to_thread(_keep, job_dir, "verify-before", cap.frame)
        return cap.frame
    except Exception as e:  # noqa: BLE001 - the flight goes on; the check then compares with the job's scene
        log.warning("job %s: no capture before the flight (%s): the check compares with the job's scene", job["id"],
                    getattr(e, "detail", e))
        return None


def _compare(scenes, job: dict[str, Any], before_frame, after_frame, job_dir: Path) -> dict[str, Any]:
    from pipeline.verify import find_placed
    plan = job.get("result") or {}
    height = float((plan.get("object") or {}).get("height_m") or 0.0)
    before = before_frame if before_frame is not None else scenes.task(job["scene_id"]).scene
    v = find_placed(before, after_frame, np.asarray(job["p_star_world"], float), height)
    _keep(job_dir, "verify-after", after_frame)
    images = {"after": f"/api/v1/jobs/{job['id']}/artefacts/verify-after.png"}
    if before_frame is not None:
        images["before"] = f"/api/v1/jobs/{job['id']}/artefacts/verify-before.png"
    return {**v.to_json(), "checked": True, "before": "preflight" if before_frame is not None else "scene",
            "images": images}


async def after_flight(camera, scenes, job: dict[str, Any], before_frame, job_dir: Path) -> dict[str, Any] | None:
    """execution.verification after a flight that ended `done`; None without a camera."""
    if camera is None or not camera.configured:
        return None
    if job.get("p_star_world") is None:
        return _not_checked("not checked: the job has no P*")
    plan = (job.get("result") or {}).get("plan") or {}
    if not plan.get("returns_to_start"):
        return _not_checked("not checked: this plan ends above P*, where the camera does not look (a file scene; "
                            "capture the scene, or plan with options.return_to_viewpoint, to check by looking)")
    t0 = time.perf_counter()
    try:
        await asyncio.to_thread(camera.wait_still)   # the return's braking tilt gone: one steady view
        _, cap = await asyncio.to_thread(camera.capture, "verify-after")
        out = await asyncio.to_thread(_compare, scenes, job, before_frame, cap.frame, job_dir)
    except DomainError as e:
        return _not_checked(f"not checked: no capture after the flight ({e.detail})")
    except Exception as e:  # noqa: BLE001 - a failed check must not turn a done flight into a failure
        log.exception("job %s: verification failed", job["id"])
        return _not_checked(f"not checked: the comparison failed ({type(e).__name__}: {e})")
    out["ms"] = round((time.perf_counter() - t0) * 1e3, 1)
    return out
