"""Placement task data model and the on-disk task directory format.

A task directory holds `task.json` plus PNG files (paths relative to the directory):

    {"instruction": "...", "category": "...",          # category optional
     "scene":  {"color": "scene_color.png", "depth": "scene_depth.png", "depth_scale": 1000.0,
                "intrinsics": {"fx","fy","cx","cy","width","height"}, "T_world_cam": [[4x4]]},
     "object": {"color", "depth", "mask", "depth_scale", "intrinsics", "T_world_cam",
                "prompt": {"points": [[u, v]], "box": [x0, y0, x1, y1], "text": "..."},   # optional
                "segmenter": "tabletop"},                                              # optional
     "ground_truth": {"p_world": [x, y, z], ...}}      # optional; extra keys are kept

Depth PNGs are 16-bit, metres = value / depth_scale, 0 = missing. Masks are 8-bit, non-zero = object.
Loading validates everything and names the offending field in its InputError.

An object view without a mask is segmented on load (pipeline/segment): with `object.prompt` when
the task stores one, else by the object's name read off the instruction; by `object.segmenter`,
else the `segmenter` argument, else $AERMANI_SEGMENTER, else `tabletop`. When no usable prompt can
be derived (tabletop cannot read names) or segmentation fails, loading raises InputError on
`object.mask` saying what to add.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from .errors import InputError
from .geometry import CameraIntrinsics, RGBDFrame, validate_pose

TASK_FILE = "task.json"


@dataclass(frozen=True, eq=False)
class ObjectObservation:
    """The held object's own RGB-D view and its binary mask. mask_source says where the mask came
    from: None = the task's mask file; else {"segmenter", "prompt", "status", "score", ...}."""

    frame: RGBDFrame
    mask: np.ndarray
    mask_source: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        m = self.mask
        if not isinstance(m, np.ndarray) or m.shape != self.frame.depth_m.shape:
            raise InputError("object.mask", f"must be HxW like the object image "
                                            f"{self.frame.width}x{self.frame.height}, got shape {getattr(m, 'shape', None)}")
        m = m.astype(bool)
        object.__setattr__(self, "mask", m)
        if not m.any():
            raise InputError("object.mask", "is empty: no pixel marks the object")
        d = self.frame.depth_m[m]
        if not np.any(np.isfinite(d) & (d > 0)):
            raise InputError("object.mask", "covers no valid depth reading: the object has no 3D points")


@dataclass(frozen=True, eq=False)
class PlacementTask:
    instruction: str
    scene: RGBDFrame
    object: ObjectObservation | None = None
    category: str | None = None
    ground_truth: dict[str, Any] | None = None
    task_id: str = "task"
    sensor: str | None = None     # the scene camera's kind (scene_model.SENSORS); None = the default

    def __post_init__(self) -> None:
        if not isinstance(self.instruction, str) or not self.instruction.strip():
            raise InputError("instruction", "must be a non-empty string")
        if self.ground_truth is not None:
            p = self.ground_truth.get("p_world")
            if p is not None:
                a = np.asarray(p, dtype=float) if _is_numeric_list(p) else None
                if a is None or a.shape != (3,) or not np.all(np.isfinite(a)):
                    raise InputError("ground_truth.p_world", f"must be [x, y, z] in metres, got {p!r}")

    @property
    def p_gt_world(self) -> np.ndarray | None:
        if self.ground_truth and self.ground_truth.get("p_world") is not None:
            return np.asarray(self.ground_truth["p_world"], dtype=float)
        return None


def _is_numeric_list(p) -> bool:
    return isinstance(p, (list, tuple)) and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in p)


# ---------------------------------------------------------------------------------------------
# PNG I/O
def read_color(path: Path, field_name: str) -> np.ndarray:
    img = _imread(path, field_name, cv2.IMREAD_COLOR)
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def write_color(path: Path, rgb: np.ndarray) -> None:
    if not cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
        raise OSError(f"could not write {path}")


def read_depth(path: Path, depth_scale: float, field_name: str) -> np.ndarray:
    raw = _imread(path, field_name, cv2.IMREAD_UNCHANGED)
    if raw.ndim != 2 or raw.dtype != np.uint16:
        raise InputError(field_name, f"{path.name} must be a single-channel 16-bit PNG, got "
                                     f"{raw.dtype} with shape {raw.shape}")
    return raw.astype(np.float32) / np.float32(depth_scale)


def write_depth(path: Path, depth_m: np.ndarray, depth_scale: float) -> None:
    d = np.nan_to_num(depth_m, nan=0.0, posinf=0.0, neginf=0.0)
    raw = np.clip(np.round(d * depth_scale), 0, 65535).astype(np.uint16)
    if not cv2.imwrite(str(path), raw):
        raise OSError(f"could not write {path}")


def read_mask(path: Path, field_name: str) -> np.ndarray:
    raw = _imread(path, field_name, cv2.IMREAD_GRAYSCALE)
    return raw > 0


def _imread(path: Path, field_name: str, flags: int) -> np.ndarray:
    if not path.is_file():
        raise InputError(field_name, f"file not found: {path}")
    img = cv2.imread(str(path), flags)
    if img is None:
        raise InputError(field_name, f"{path.name} is not a readable image")
    return img


# ---------------------------------------------------------------------------------------------
def _require(d: dict, key: str, where: str):
    if key not in d:
        raise InputError(f"{where}.{key}" if where else key, "is missing")
    return d[key]


def _load_frame(root: Path, d: Any, where: str) -> tuple[RGBDFrame, dict]:
    if not isinstance(d, dict):
        raise InputError(where, f"must be an object, got {type(d).__name__}")
    scale = _require(d, "depth_scale", where)
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not scale > 0:
        raise InputError(f"{where}.depth_scale", f"must be a positive number (PNG value per metre), got {scale!r}")
    intr = CameraIntrinsics.from_dict(_require(d, "intrinsics", where), f"{where}.intrinsics")
    T = validate_pose(_require(d, "T_world_cam", where), f"{where}.T_world_cam")
    color = read_color(root / str(_require(d, "color", where)), f"{where}.color")
    depth = read_depth(root / str(_require(d, "depth", where)), float(scale), f"{where}.depth")
    frame = RGBDFrame(color=color, depth_m=depth, intrinsics=intr, T_world_cam=T, name=where)
    return frame, d


def read_task_doc(task_dir: str | Path) -> dict[str, Any]:
    """task.json of a task directory as a dict. Raises InputError naming what is wrong."""
    root = Path(task_dir)
    path = root / TASK_FILE
    if not path.is_file():
        raise InputError(TASK_FILE, f"not found in {root}: is this a task directory?")
    try:
        doc = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise InputError(TASK_FILE, f"is not valid JSON ({e})") from None
    if not isinstance(doc, dict):
        raise InputError(TASK_FILE, "must hold a JSON object")
    return doc


def load_frame(task_dir: str | Path, part: str) -> RGBDFrame:
    """One validated RGB-D view of a task ("scene" or "object"), without the rest of the task:
    an object view can be read (to segment it) before it has a mask."""
    root = Path(task_dir)
    doc = read_task_doc(root)
    if not isinstance(doc.get(part), dict):
        raise InputError(part, f"is missing: the task has no {part} view")
    frame, _ = _load_frame(root, doc[part], part)
    return frame


def load_task(task_dir: str | Path, segmenter: str | None = None) -> PlacementTask:
    """Read and validate a task directory. Raises InputError naming the bad field.

    segmenter: the backend for an object view without a mask (see the module docstring)."""
    root = Path(task_dir)
    doc = read_task_doc(root)
    scene, _ = _load_frame(root, _require(doc, "scene", ""), "scene")
    obj = None
    if doc.get("object") is not None:
        oframe, od = _load_frame(root, doc["object"], "object")
        if od.get("mask") is not None:
            mask = read_mask(root / str(od["mask"]), "object.mask")
            obj = ObjectObservation(frame=oframe, mask=mask)
        else:
            obj = segment_object_view(oframe, od, doc.get("instruction", ""), segmenter)
    gt = doc.get("ground_truth")
    if gt is not None and not isinstance(gt, dict):
        raise InputError("ground_truth", "must be an object")
    sensor = doc["scene"].get("sensor")
    if sensor is not None:
        from .scene_model import sensor_model
        if not isinstance(sensor, str):
            raise InputError("scene.sensor", f"must be a sensor name, got {sensor!r}")
        sensor_model(sensor)          # raises InputError naming the known sensors
    return PlacementTask(instruction=doc.get("instruction", ""), scene=scene, object=obj,
                         category=doc.get("category"), ground_truth=gt, task_id=doc.get("task_id", root.name),
                         sensor=sensor)


def segment_object_view(frame: RGBDFrame, od: dict, instruction: str, segmenter: str | None = None) -> ObjectObservation:
    """The object view's mask from a segmenter (a task without object.mask)."""
    import os
    from .segment import SegmentPrompt, get_segmenter
    from .segment.base import object_name_from_instruction
    backend = od.get("segmenter") or segmenter or os.environ.get("AERMANI_SEGMENTER") or "tabletop"
    if od.get("prompt") is not None:
        prompt = SegmentPrompt.from_json(od["prompt"], "object.prompt")
        how = "object.prompt"
    else:
        name = object_name_from_instruction(instruction)
        if name is None:
            raise InputError("object.mask", "is missing and no prompt can be derived: the instruction names no object "
                             "that can be read off; add object.mask, or object.prompt {\"points\": [[u, v]]} (a click "
                             "on the object in object_color.png), or run `aermani-place segment TASK_DIR --click U,V --save`")
        prompt = SegmentPrompt(text=name)
        how = "instruction"
    if prompt.text and not prompt.points and prompt.box is None and backend == "tabletop":
        raise InputError("object.mask", f"is missing and the only prompt is the object's name ({prompt.text!r}, from the "
                         f"{how}), which tabletop cannot segment by: add object.prompt {{\"points\": [[u, v]]}} or "
                         "{\"box\": [x0, y0, x1, y1]}, or set object.segmenter / AERMANI_SEGMENTER to sam-http or sam "
                         "(SAM 3 segments by name), or run `aermani-place segment TASK_DIR --click U,V --save`")
    import asyncio
    seg = get_segmenter(backend)
    res = asyncio.run(seg.segment(frame, prompt)) if not _loop_running() else _run_in_thread(seg, frame, prompt)
    if not res.ok:
        raise InputError("object.mask", f"is missing and segmenting the object view with {backend} ({prompt.kind} from "
                         f"the {how}) failed: {res.status}: {res.message}")
    src = {"segmenter": backend, "prompt": prompt.to_json(), "from": how, "status": str(res.status),
           "score": res.score, "message": res.message}
    return ObjectObservation(frame=frame, mask=res.mask, mask_source=src)


def _loop_running() -> bool:
    import asyncio
    try:
        asyncio.get_running_loop()
        return True
    except RuntimeError:
        return False


def _run_in_thread(seg, frame, prompt):
    """load_task called from inside an event loop (the API): segment on a private loop in a thread."""
    import asyncio
    from concurrent.futures import ThreadPoolExecutor
    with ThreadPoolExecutor(1) as ex:
        return ex.submit(lambda: asyncio.run(seg.segment(frame, prompt))).result()


def save_task(task: PlacementTask, task_dir: str | Path, depth_scale: float = 1000.0) -> Path:
    """Write a task directory (PNG files + task.json). Returns the directory."""
    root = Path(task_dir)
    root.mkdir(parents=True, exist_ok=True)

    def frame_doc(f: RGBDFrame, prefix: str) -> dict:
        write_color(root / f"{prefix}_color.png", f.color)
        write_depth(root / f"{prefix}_depth.png", f.depth_m, depth_scale)
        return {"color": f"{prefix}_color.png", "depth": f"{prefix}_depth.png", "depth_scale": depth_scale,
                "intrinsics": f.intrinsics.to_dict(), "T_world_cam": np.asarray(f.T_world_cam).tolist()}

    doc: dict[str, Any] = {"task_id": task.task_id, "instruction": task.instruction}
    if task.category:
        doc["category"] = task.category
    doc["scene"] = frame_doc(task.scene, "scene")
    if task.sensor is not None:
        doc["scene"]["sensor"] = task.sensor
    if task.object is not None:
        od = frame_doc(task.object.frame, "object")
        cv2.imwrite(str(root / "object_mask.png"), task.object.mask.astype(np.uint8) * 255)
        od["mask"] = "object_mask.png"
        if task.object.mask_source is not None:
            od["mask_source"] = task.object.mask_source
        doc["object"] = od
    if task.ground_truth is not None:
        doc["ground_truth"] = task.ground_truth
    (root / TASK_FILE).write_text(json.dumps(doc, indent=1))
    return root
