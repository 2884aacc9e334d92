"""/api/v1/camera (status, the live preview) and POST /api/v1/scenes/capture (the current frame
as a scene, optionally with a job on it). A recording (server/camera_recording.py) takes `at_s`."""
from __future__ import annotations

import asyncio
import time
from typing import Any

from fastapi import APIRouter, Query
from fastapi.responses import Response

from ..deps import Auth, ConsoleDep, EngineDep, ScenesDep
from ..domain_errors import InvalidInput
from ..errors import responses
from ..camera import PREVIEW_MAX_AGE_S
from ..schemas import CameraStatus, CaptureOut, CaptureRequest
from .scenes import scene_detail

router = APIRouter(tags=["camera"])
FLYING_PREVIEW_AGE_S = 5.0

AT_S_DOC = "a recording: the frame's time, s after its first colour frame (the nearest frame; default the current time)"


def _at(camera, at_s: float | None) -> dict[str, float]:
    """The time argument for the camera: only a recording has one."""
    if at_s is None:
        return {}
    if not getattr(camera, "is_recording", False):
        raise InvalidInput("at_s is a recording's time; this console's camera is live (it gives the frame it "
                           "sees now): leave at_s out, or serve a recording with --camera-recording", field="at_s")
    return {"at_s": at_s}


@router.get("/camera", response_model=CameraStatus, summary="The vehicle's camera: configured, link, pose stream")
async def camera_status(console: ConsoleDep) -> Any:
    return console.camera.status()


@router.get("/camera/preview.jpg", response_class=Response, responses={
    **responses(409, 422, 503), 200: {"content": {"image/jpeg": {}}, "description": "the camera's current view, 320 px wide; a recording's "
                                                          "says its frame's time in X-Frame-At-S (s after the first)",
           "headers": {"X-Frame-At-S": {"description": "a recording: the frame's time", "schema": {"type": "string"}}}}},
    summary="A low-rate live preview (rendered when asked, at most one frame per 0.5 s; per 5 s while a job flies); "
            "a recording's frame at `at_s`")
async def camera_preview(console: ConsoleDep, at_s: float | None = Query(None, description=AT_S_DOC)) -> Any:
    headers = {"Cache-Control": "no-store"}
    if getattr(console.camera, "is_recording", False):   # which frame the time gave: the page shows it
        jpg, frame_at_s = await asyncio.to_thread(console.camera.preview_at, at_s)
        headers["X-Frame-At-S"] = f"{frame_at_s:.6f}"
    else:
        _at(console.camera, at_s)   # refuses a time on a live camera
        # while a job flies, the last preview is served for longer: the render shares the host's cores
        # with the vehicle's setpoint stream (a stall on a loaded 2-core host holds the vehicle)
        flying = console.vehicle.holder_job_id is not None
        jpg = await asyncio.to_thread(console.camera.preview_jpeg, FLYING_PREVIEW_AGE_S if flying else PREVIEW_MAX_AGE_S)
    return Response(jpg, media_type="image/jpeg", headers=headers)


@router.post("/scenes/capture", response_model=CaptureOut, status_code=201, dependencies=Auth,
             responses=responses(401, 409, 422, 503),
             summary="Store the camera's current frame as a scene (pose from the vehicle's pose stream), "
                     "and start a job on it when asked")
async def capture_scene(body: CaptureRequest, console: ConsoleDep, scenes: ScenesDep, engine: EngineDep) -> Any:
    from ..captures import store_capture
    t0 = time.perf_counter()
    at = _at(console.camera, body.at_s)
    frame, cap = await asyncio.to_thread(console.camera.capture, **at)
    t1 = time.perf_counter()
    obj_scene = body.object_scene_id or console.held_object_scene()
    extra = console.camera.scene_meta(cap) if getattr(console.camera, "is_recording", False) else None
    sid = await asyncio.to_thread(store_capture, scenes, cap, camera_id=console.camera.camera_id,
                                  label=body.name or (f"Recording {cap.at_s:.3f} s" if extra else None),
                                  instruction=body.instruction, scene_id=body.scene_id, object_scene_id=obj_scene,
                                  extra_meta=extra)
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
    # the reply from what was just written and validated: no second load of the task
    info = await asyncio.to_thread(scenes.info, sid)
    obj_intr = await asyncio.to_thread(_object_intrinsics, scenes, sid)
    scene = scene_detail(info, cap.frame.intrinsics.to_dict(), cap.frame.T_world_cam.tolist(), obj_intr)
    return {"scene": scene, "job": job, "timings_ms": {"grab": round((t1 - t0) * 1e3, 1),
                                                       "store": round((t2 - t1) * 1e3, 1),
                                                       "total": round((time.perf_counter() - t0) * 1e3, 1)}}


def _object_intrinsics(scenes, sid: str) -> dict | None:
    import json

    from pipeline.task import TASK_FILE
    obj = json.loads((scenes.path(sid) / TASK_FILE).read_text()).get("object")
    return None if not isinstance(obj, dict) else obj.get("intrinsics")
