"""/api/v1/jobs: placement jobs (create, list, get, override, confirm, abort, replay, artefacts)."""
from __future__ import annotations

import asyncio
import json
from typing import Annotated, Any

from fastapi import APIRouter, Header, Query, Response
from fastapi.responses import FileResponse, PlainTextResponse

from .. import artefacts
from ..deps import Auth, EngineDep, ScenesDep
from ..domain_errors import NotFound
from ..errors import responses
from ..jobs import JobEngine
from ..lifecycle import JobState
from ..schemas import Abort, Confirm, Job, JobCreate, JobList, Pixel

router = APIRouter(prefix="/jobs", tags=["jobs"])

ARTEFACTS = {
    "edited.png": "image/png", "overlay.png": "image/png", "trajectory.json": "application/json",
    "trajectory.csv": "text/csv", "object.ply": "application/octet-stream", "object_x_init.ply": "application/octet-stream",
    "scene.ply": "application/octet-stream", "height.svg": "image/svg+xml", "flight.json": "application/json",
    "verify-before.png": "image/png", "verify-after.png": "image/png",   # the verification's captures
}


def _with_history(engine: JobEngine, job: dict, history: list, revisions: list) -> dict:
    return {**engine.public(job), "history": history, "revisions": revisions}


async def _full(engine: JobEngine, job: dict) -> dict:
    """The job as returned (this state) with its history and revisions as stored now."""
    _, history, revisions = await engine.job_view(job["id"])
    return _with_history(engine, job, history, revisions)


@router.post("", response_model=Job, status_code=202, dependencies=Auth, responses=responses(401, 404, 409, 422),
             summary="Create a placement job (202: it runs; follow its URL or its events)")
async def create_job(body: JobCreate, response: Response, engine: EngineDep,
                     idempotency_key: Annotated[str | None, Header(max_length=255)] = None) -> Any:
    req = body.model_dump(mode="json")
    req["options"] = {k: v for k, v in req["options"].items() if v is not None}
    job, created = await engine.create(req, idempotency_key)
    response.headers["Location"] = f"/api/v1/jobs/{job['id']}"
    if not created:
        response.status_code = 200
    return await _full(engine, job)


@router.get("", response_model=JobList, responses=responses(422), summary="List jobs, newest first")
async def list_jobs(engine: EngineDep, state: Annotated[list[JobState] | None, Query()] = None,
                    limit: Annotated[int, Query(ge=1, le=200)] = 50, offset: Annotated[int, Query(ge=0, le=10**9)] = 0) -> Any:
    jobs, total = await engine.list([str(s) for s in state] if state else None, limit, offset)
    return {"jobs": [engine.public(j) for j in jobs], "total": total, "limit": limit, "offset": offset}


@router.get("/{job_id}", response_model=Job, responses=responses(404), summary="One job with its history")
async def get_job(job_id: str, engine: EngineDep) -> Any:
    return _with_history(engine, *await engine.job_view(job_id))


@router.post("/{job_id}/override", response_model=Job, dependencies=Auth, responses=responses(401, 404, 409, 422),
             summary="Plan again from this pixel (a new plan revision); Click mode's localization")
async def override(job_id: str, body: Pixel, engine: EngineDep) -> Any:
    return await _full(engine, await engine.override(job_id, list(body.pixel), via=body.via))


@router.post("/{job_id}/confirm", response_model=Job, status_code=202, dependencies=Auth,
             responses={**responses(401, 404, 409, 422), 200: {"model": Job, "description": "already confirmed: the same execution"}},
             summary="Fly the plan revision the operator saw (the only way a job reaches the vehicle)")
async def confirm(job_id: str, body: Confirm, response: Response, engine: EngineDep) -> Any:
    job, started = await engine.confirm(job_id, body.plan_revision)
    if not started:
        response.status_code = 200
    return await _full(engine, job)


@router.post("/{job_id}/abort", response_model=Job, dependencies=Auth, responses=responses(401, 404, 409, 422),
             summary="Cancel localization in flight, drop a plan, or abort the flight (hold or climb)")
async def abort(job_id: str, engine: EngineDep, body: Abort | None = None) -> Any:
    return await _full(engine, await engine.abort(job_id, (body or Abort()).reason))


@router.post("/{job_id}/replay", response_model=Job, status_code=201, dependencies=Auth, responses=responses(401, 404, 409, 422),
             summary="A new job re-running this job's stored localization through today's pipeline")
async def replay(job_id: str, engine: EngineDep) -> Any:
    job, _ = await engine.replay(job_id)
    return await _full(engine, job)


@router.get("/{job_id}/revisions/{revision}", responses={**responses(404), 200: {"content": {"application/json": {}},
            "description": "that revision's full placement result"}}, summary="A stored plan revision")
async def get_revision(job_id: str, revision: int, engine: EngineDep) -> Any:
    return await engine.revision(job_id, revision)


@router.get("/{job_id}/artefacts/{name}", response_class=Response,
            responses={**responses(404), 200: {"content": {m: {} for m in set(ARTEFACTS.values())},
                                                "description": "the artefact"}},
            summary="edited.png, overlay.png, trajectory.json|csv, object.ply, object_x_init.ply, scene.ply, height.svg, "
                    "flight.json, verify-before.png, verify-after.png")
async def artefact(job_id: str, name: str, engine: EngineDep, scenes: ScenesDep, revision: int | None = Query(None, ge=1, le=10**9)) -> Any:
    job = await engine.get(job_id)
    if name not in ARTEFACTS:
        raise NotFound(f"no artefact {name!r}; one of {', '.join(ARTEFACTS)}")
    rev = revision or job["revision"]
    jd = engine.jobs_dir / job_id
    media = ARTEFACTS[name]
    if name == "overlay.png":
        stored = await engine.stored_revision(job_id, rev) if rev else None
        scene = await asyncio.to_thread(scenes.task, job["scene_id"])
        png = await asyncio.to_thread(artefacts.overlay_png, job_id, jd / "edited.png", scene.scene.color, stored)
        return Response(png, media_type=media)
    if name == "scene.ply":
        data = await asyncio.to_thread(_scene_ply, scenes, job["scene_id"])
        return Response(data, media_type=media, headers={"Content-Disposition": f'attachment; filename="{job["scene_id"]}.ply"'})
    path = {"edited.png": jd / "edited.png", "trajectory.json": jd / f"rev-{rev}" / "plan.json",
            "trajectory.csv": jd / f"rev-{rev}" / "trajectory.csv", "object.ply": jd / f"rev-{rev}" / "object_at_p_star.ply",
            "object_x_init.ply": jd / f"rev-{rev}" / "object_at_x_init.ply", "height.svg": jd / "height.svg",
            "flight.json": jd / "flight.json", "verify-before.png": jd / "verify-before.png",
            "verify-after.png": jd / "verify-after.png"}[name]
    if not path.is_file():
        raise NotFound(f"job {job_id} has no {name}" + ("" if rev else " (no plan yet)"))
    if name == "trajectory.json":
        doc = json.loads(await asyncio.to_thread(path.read_text))
        keep = ("status", "pixel", "p_star_world", "trajectory", "t_release_s", "release_p_world", "limits", "plan")
        return Response(json.dumps({k: doc.get(k) for k in keep}), media_type=media)
    if name == "trajectory.csv":
        return PlainTextResponse(await asyncio.to_thread(path.read_text), media_type="text/csv")
    return FileResponse(path, media_type=media, headers={"Cache-Control": "no-cache"})


@router.get("/{job_id}/record.mcap", response_class=Response,
            responses={**responses(404), 200: {"content": {"application/octet-stream": {}},
                                                "description": "the job's record (MCAP, foxglove JSON-schema messages)"}},
            summary="The job's record for Foxglove: scene image, depth and cloud, edit, object clouds, P_init/P*, "
                    "trajectory and setpoints, flown gripper (MCAP)")
async def record_mcap(job_id: str, engine: EngineDep, scenes: ScenesDep) -> Any:
    job = await engine.get(job_id)
    data = await asyncio.to_thread(_record, job, engine.jobs_dir / job_id, scenes)
    return Response(data, media_type="application/octet-stream",
                    headers={"Content-Disposition": f'attachment; filename="job-{job_id}.mcap"'})


def _record(job: dict, jd, scenes) -> bytes:
    """The record's parts from what the job's artefacts hold (server/record.py writes them)."""
    from .. import record
    task = scenes.task(job["scene_id"])
    f = task.scene
    parts = record.RecordParts(job["id"], float(job["created_at"]), f.color, f.depth_m, f.intrinsics.K,
                               f.T_world_cam, scene_points=artefacts.scene_cloud(f, max_points=60_000))
    if (jd / "edited.png").is_file():
        parts.edited_png = (jd / "edited.png").read_bytes()
    plan = job.get("result") or {}
    rev = jd / f"rev-{job.get('revision') or 0}"
    for attr, name in (("object_points", "object_at_p_star.ply"), ("object_points_init", "object_at_x_init.ply")):
        if (rev / name).is_file():
            setattr(parts, attr, record.read_ply((rev / name).read_bytes()))
    parts.p_init_world, parts.p_star_world = plan.get("p_init_world"), plan.get("p_star_world")
    parts.trajectory = plan.get("trajectory") or []
    ex = job.get("execution") or {}
    if ex.get("confirmed_at") is not None:
        parts.t_flight_s = float(ex["confirmed_at"])
        if (jd / "flight.json").is_file():
            fl = json.loads((jd / "flight.json").read_text())
            parts.flown, parts.t_release_s = fl.get("flown") or [], fl.get("t_release_s")
    return record.mcap_bytes(parts)


def _scene_ply(scenes, scene_id: str) -> bytes:
    p, col = artefacts.scene_cloud(scenes.task(scene_id).scene)
    return artefacts.ply_bytes(p, col)
