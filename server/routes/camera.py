"""/api/v1/camera (status, the live preview) and POST /api/v1/scenes/capture (the current frame
as a scene, optionally with a job on it)."""
from __future__ import annotations

import asyncio
import time
from typing import Any

from fastapi import APIRouter
from fastapi.responses import Response

from ..deps import Auth, ConsoleDep, EngineDep, ScenesDep
from ..errors import responses
from ..schemas import CameraStatus, CaptureOut, CaptureRequest
from .scenes import get_scene

router = APIRouter(tags=["camera"])


@router.get("/camera", response_model=CameraStatus, summary="The vehicle's camera: configured, link, pose stream")
async def camera_status(console: ConsoleDep) -> Any:
    return console.camera.status()


@router.get("/camera/preview.jpg", response_class=Response, responses={
    **responses(409, 503), 200: {"content": {"image/jpeg": {}}, "description": "the camera's current view, 320 px wide"}},
    summary="A low-rate live preview (rendered when asked, at most one frame per 0.5 s)")
async def camera_preview(console: ConsoleDep) -> Any:
    jpg = await asyncio.to_thread(console.camera.preview_jpeg)
    return Response(jpg, media_type="image/jpeg", headers={"Cache-Control": "no-store"})


@router.post("/scenes/capture", response_model=CaptureOut, status_code=201, dependencies=Auth,
             responses=responses(401, 409, 422, 503),
             summary="Store the camera's current frame as a scene (pose from the vehicle's pose stream), "
                     "and start a job on it when asked")
async def capture_scene(body: CaptureRequest, console: ConsoleDep, scenes: ScenesDep, engine: EngineDep) -> Any:
    from ..captures import store_capture
    t0 = time.perf_counter()
    frame, cap = await asyncio.to_thread(console.camera.capture)
    t1 = time.perf_counter()
    obj_scene = body.object_scene_id or console.held_object_scene()
    sid = await asyncio.to_thread(store_capture, scenes, cap, camera_id=console.camera.camera_id, label=body.name,
                                  instruction=body.instruction, scene_id=body.scene_id, object_scene_id=obj_scene)
    t2 = time.perf_counter()
    if console.bridge is not None:
        console.bridge.scene_selected(sid)
    job = None
    if body.start_job is not None:
        req = {"scene_id": sid, **body.start_job.model_dump(mode="json")}   # as POST /jobs builds it
        req["options"] = {k: v for k, v in req["options"].items() if v is not None}
        req["instruction"] = req.get("instruction") or body.instruction
        job, _ = await engine.create(req)
        job = engine.public(job)
    scene = await get_scene(sid, scenes)
    return {"scene": scene, "job": job, "timings_ms": {"grab": round((t1 - t0) * 1e3, 1),
                                                       "store": round((t2 - t1) * 1e3, 1),
                                                       "total": round((time.perf_counter() - t0) * 1e3, 1)}}
