"""/api/v1/scenes: the scene library (list, get, images, upload, object segmentation)."""
from __future__ import annotations

import asyncio
import json
from typing import Annotated, Any

from fastapi import APIRouter, File, Form, Request, UploadFile
from fastapi.responses import FileResponse, Response

from ..deps import Auth, ScenesDep, SettingsDep
from ..domain_errors import DomainError, InvalidInput, NotFound, TooLarge
from ..errors import responses
from ..scenes import SceneLibrary, check_scene_id
from ..segmenting import segment_object as _segment
from ..schemas import SceneDetail, SceneInfo, SceneList, SegmentRequest, SegmentResponse

router = APIRouter(prefix="/scenes", tags=["scenes"])
IMAGES = ("color", "depth", "edited", "object_color", "object_depth", "object_mask", "object_mask_overlay")


@router.get("", response_model=SceneList, summary="List the scene library")
async def list_scenes(scenes: ScenesDep) -> Any:
    return {"scenes": await asyncio.to_thread(scenes.list)}


@router.get("/{scene_id}", response_model=SceneDetail, responses=responses(404, 422), summary="One scene")
async def get_scene(scene_id: str, scenes: ScenesDep) -> Any:
    info = await asyncio.to_thread(scenes.info, scene_id)
    try:
        task = await asyncio.to_thread(scenes.task, scene_id)
    except DomainError as e:
        if e.field != "object.mask":
            raise
        task = None   # an object view still to be segmented: the scene is shown, jobs are refused until then
    if task is None:
        obj_frame = await asyncio.to_thread(scenes.object_frame, scene_id)
        from pipeline.task import load_frame
        scene_frame = await asyncio.to_thread(load_frame, scenes.path(scene_id), "scene")
        images = {k: f"/api/v1/scenes/{scene_id}/images/{k}.png" for k in ("color", "depth", "object_color", "object_depth",
                                                                            "object_mask_overlay")}
        if info["has_edit"]:
            images["edited"] = f"/api/v1/scenes/{scene_id}/images/edited.png"
        return {**info, "intrinsics": scene_frame.intrinsics.to_dict(), "T_world_cam": scene_frame.T_world_cam.tolist(),
                "object_intrinsics": obj_frame.intrinsics.to_dict(), "images": images}
    return scene_detail(info, task.scene.intrinsics.to_dict(), task.scene.T_world_cam.tolist(),
                        task.object.frame.intrinsics.to_dict() if task.object is not None else None)


def scene_detail(info: dict[str, Any], intrinsics: dict, T_world_cam, object_intrinsics: dict | None) -> dict[str, Any]:
    """GET /scenes/{id}'s body for a scene that loads (a capture builds it from what it just wrote)."""
    scene_id = info["id"]
    images = {k: f"/api/v1/scenes/{scene_id}/images/{k}.png" for k in ("color", "depth")}
    if info["has_edit"]:
        images["edited"] = f"/api/v1/scenes/{scene_id}/images/edited.png"
    if info["has_object"]:
        for k in ("object_color", "object_depth", "object_mask_overlay") + (("object_mask",) if info["has_object_mask"] else ()):
            images[k] = f"/api/v1/scenes/{scene_id}/images/{k}.png"
    return {**info, "intrinsics": intrinsics, "T_world_cam": T_world_cam, "object_intrinsics": object_intrinsics,
            "images": images}


@router.get("/{scene_id}/images/{name}.png", response_class=Response, responses={**responses(404, 422),
            200: {"content": {"image/png": {}}, "description": "the image as PNG"}}, summary="A scene image as PNG")
async def scene_image(scene_id: str, name: str, scenes: ScenesDep) -> Any:
    check_scene_id(scene_id)
    if name not in IMAGES:
        raise NotFound(f"no image {name!r}; one of {', '.join(IMAGES)}")
    if name == "object_mask_overlay":
        png = await asyncio.to_thread(_mask_overlay_png, scenes, scene_id)
        return Response(png, media_type="image/png", headers={"Cache-Control": "no-cache"})
    path = await asyncio.to_thread(scenes.image_png, scene_id, name)
    if path.suffix.lower() != ".png":  # a JPEG upload: serve it as PNG as promised
        png = await asyncio.to_thread(_to_png, path)
        return Response(png, media_type="image/png")
    return FileResponse(path, media_type="image/png", headers={"Cache-Control": "no-cache"})


def _to_png(path) -> bytes:
    import cv2
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    ok, buf = cv2.imencode(".png", img)
    return buf.tobytes()


def _mask_overlay_png(scenes: SceneLibrary, scene_id: str) -> bytes:
    import cv2

    from pipeline.segment import mask_overlay
    frame = scenes.object_frame(scene_id)
    task = None
    try:
        task = scenes.task(scene_id)
    except DomainError:
        pass
    mask = task.object.mask if task is not None and task.object is not None else None
    ok, buf = cv2.imencode(".png", cv2.cvtColor(mask_overlay(frame.color, mask), cv2.COLOR_RGB2BGR))
    return buf.tobytes()


async def _read_limited(f: UploadFile | None, field: str, limit: int) -> bytes | None:
    if f is None:
        return None
    data = await f.read(limit + 1)
    if len(data) > limit:
        raise TooLarge(f"is larger than the {limit / 1e6:.0f} MB upload limit", field=field)
    return data


def _json_field(text: str | None, field: str, required: bool = True) -> Any:
    if text is None or text == "":
        if required:
            raise InvalidInput("is missing", field=field)
        return None
    try:
        return json.loads(text)
    except ValueError as e:
        raise InvalidInput(f"is not valid JSON ({e})", field=field) from None


@router.post("", response_model=SceneInfo, status_code=201, dependencies=Auth,
             responses=responses(401, 409, 413, 422), summary="Upload a scene (by parts, or a zipped task directory)")
async def create_scene(
    request: Request, scenes: ScenesDep, settings: SettingsDep,
    scene_color: Annotated[UploadFile | None, File(description="scene colour image, PNG or JPEG")] = None,
    scene_depth: Annotated[UploadFile | None, File(description="scene depth, 16-bit PNG")] = None,
    depth_scale: Annotated[float | None, Form(description="depth PNG value per metre (1000 = millimetres)")] = None,
    intrinsics: Annotated[str | None, Form(description='JSON {"fx","fy","cx","cy","width","height"}')] = None,
    T_world_cam: Annotated[str | None, Form(description="JSON 4x4 camera pose in the world (SE(3))")] = None,
    instruction: Annotated[str | None, Form(max_length=500)] = None,
    scene_id: Annotated[str | None, Form(max_length=80, description="default: generated")] = None,
    label: Annotated[str | None, Form(max_length=120)] = None,
    category: Annotated[str | None, Form(max_length=60)] = None,
    object_color: Annotated[UploadFile | None, File()] = None,
    object_depth: Annotated[UploadFile | None, File()] = None,
    object_mask: Annotated[UploadFile | None, File(description="8-bit PNG, non-zero = object (optional: segment it later)")] = None,
    object_depth_scale: Annotated[float | None, Form()] = None,
    object_intrinsics: Annotated[str | None, Form()] = None,
    object_T_world_cam: Annotated[str | None, Form()] = None,
    task_zip: Annotated[UploadFile | None, File(description="a zipped task directory instead of the parts")] = None,
) -> Any:
    limit = int(settings.max_upload_mb * 1e6)
    cl = request.headers.get("content-length")
    if cl and cl.isdigit() and int(cl) > 4 * limit:
        raise TooLarge(f"the request is larger than the upload limit ({settings.max_upload_mb:.0f} MB a file)")
    if task_zip is not None:
        data = await _read_limited(task_zip, "task_zip", limit)
        sid = await asyncio.to_thread(scenes.create_from_zip, data, scene_id, label)
        return await asyncio.to_thread(scenes.info, sid)
    if scene_color is None:
        raise InvalidInput("is missing: upload scene_color + scene_depth + depth_scale + intrinsics "
                           "+ T_world_cam, or task_zip", field="scene_color")
    if scene_depth is None:
        raise InvalidInput("is missing (a 16-bit PNG)", field="scene_depth")
    if depth_scale is None or not (depth_scale > 0 and depth_scale < 1e7):
        raise InvalidInput("must be a positive number (PNG value per metre)", field="depth_scale")
    intr = _json_field(intrinsics, "intrinsics")
    pose = _json_field(T_world_cam, "T_world_cam")
    obj = None
    if object_color is not None or object_depth is not None:
        if object_color is None or object_depth is None:
            raise InvalidInput("an object view needs object_color and object_depth",
                               field="object_color" if object_color is None else "object_depth")
        if object_depth_scale is None or not (object_depth_scale > 0 and object_depth_scale < 1e7):
            raise InvalidInput("must be a positive number", field="object_depth_scale")
        obj = {"color": await _read_limited(object_color, "object_color", limit),
               "depth": await _read_limited(object_depth, "object_depth", limit),
               "mask": await _read_limited(object_mask, "object_mask", limit),
               "depth_scale": object_depth_scale,
               "intrinsics": _json_field(object_intrinsics, "object_intrinsics"),
               "T_world_cam": _json_field(object_T_world_cam, "object_T_world_cam")}
    color = await _read_limited(scene_color, "scene_color", limit)
    depth = await _read_limited(scene_depth, "scene_depth", limit)
    sid = await asyncio.to_thread(scenes.create_from_parts, scene_color=color, scene_depth=depth, depth_scale=depth_scale,
                                  intrinsics=intr, T_world_cam=pose, instruction=instruction or "", scene_id=scene_id,
                                  label=label, category=category, obj=obj)
    return await asyncio.to_thread(scenes.info, sid)


@router.post("/{scene_id}/segment", response_model=SegmentResponse, dependencies=Auth,
             responses=responses(401, 404, 409, 422), summary="Segment the held object in the scene's object view")
async def segment_object(scene_id: str, body: SegmentRequest, scenes: ScenesDep) -> Any:
    return await _segment(scenes, scene_id, body)
