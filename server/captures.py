"""A camera capture stored as a scene in the library (source "capture"): the frame's colour and
depth as the task directory's PNGs, its pose from the vehicle's pose stream, its time and camera
in console.json, and the held object's view copied from the scene that has it (the demo: the
sample task's battery), so a job runs on it as on any scene. Blocking: call it off the loop."""
from __future__ import annotations

import json
import shutil
import time
import uuid
from typing import Any

import cv2
import numpy as np

from pipeline.task import TASK_FILE, write_depth

from .scenes import META_FILE, SceneLibrary

DEPTH_SCALE = 1000.0   # PNG value per metre: millimetres, 65 m range


def new_capture_id() -> str:
    return time.strftime("cap-%Y%m%d-%H%M%S-", time.gmtime()) + uuid.uuid4().hex[:4]


def _copy_object(scenes: SceneLibrary, object_scene_id: str, staging) -> tuple[dict[str, Any] | None, str | None]:
    """(the object section of task.json, that scene's instruction), its files copied into staging."""
    src = scenes.path(object_scene_id)
    doc = json.loads((src / TASK_FILE).read_text())
    obj = doc.get("object")
    if not isinstance(obj, dict):
        return None, doc.get("instruction")
    out = dict(obj)
    for k in ("color", "depth", "mask"):
        if obj.get(k):
            name = f"object_{k}{(src / obj[k]).suffix}"
            shutil.copyfile(src / obj[k], staging / name)
            out[k] = name
    return out, doc.get("instruction")


def store_capture(scenes: SceneLibrary, cap, *, camera_id: str, label: str | None = None,
                  instruction: str | None = None, scene_id: str | None = None,
                  object_scene_id: str | None = None, purpose: str = "operator",
                  extra_meta: dict[str, Any] | None = None) -> str:
    """Write `cap` (vehicle.camera.scene.CapturedScene, or a recording's server.camera_recording.
    RecordedCapture: no body pose or lookup when the recording gives the camera's) as a new scene;
    `extra_meta` goes into console.json (a recording's path and time). Returns its id."""
    sid = scene_id or new_capture_id()
    sid = scenes._new_id(sid)
    st = scenes._stage()
    try:
        f = cap.frame
        cv2.imwrite(str(st / "scene_color.png"), cv2.cvtColor(f.color, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 1])
        write_depth(st / "scene_depth.png", f.depth_m, DEPTH_SCALE)
        obj, obj_instruction = (None, None) if object_scene_id is None else _copy_object(scenes, object_scene_id, st)
        doc: dict[str, Any] = {"task_id": sid, "instruction": instruction or obj_instruction or "place the object",
                               "scene": {"color": "scene_color.png", "depth": "scene_depth.png",
                                         "depth_scale": DEPTH_SCALE, "intrinsics": f.intrinsics.to_dict(),
                                         "T_world_cam": np.asarray(f.T_world_cam).tolist()}}
        if obj is not None:
            doc["object"] = obj
        (st / TASK_FILE).write_text(json.dumps(doc))
        when = time.time()
        meta = {"label": label or time.strftime("Capture %H:%M:%S", time.localtime(when)), "source": "capture",
                "captured_at": when, "t_vehicle_s": cap.t_s, "camera": camera_id, "purpose": purpose,
                "T_world_body": None if cap.T_world_body is None else np.round(cap.T_world_body, 7).tolist(),
                "pose_lookup": None if cap.lookup is None else {
                    "t_before_s": cap.lookup.t_before_s, "t_after_s": cap.lookup.t_after_s, "held_s": cap.lookup.held_s},
                "object_from": object_scene_id, **(extra_meta or {})}
        (st / META_FILE).write_text(json.dumps(meta))
    except BaseException:
        shutil.rmtree(st, ignore_errors=True)
        raise
    return scenes._commit(st, sid, None)
