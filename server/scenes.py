"""The scene library: task directories under one folder, each a scene id.

A scene is a task directory (pipeline/task.py's format). A stored edit for the `replay`
localizer lies beside it as `edited.png`. Loading goes through the pipeline's own validated
loader; uploads are written to a staging folder, validated with that loader, then moved in, so a
bad upload never leaves a half scene in the library.
"""
from __future__ import annotations

import io
import json
import re
import shutil
import uuid
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import InputError
from pipeline.lru import LRU
from pipeline.scene_model import build_scene_model
from pipeline.task import TASK_FILE, PlacementTask, load_frame, load_task

from .domain_errors import Conflict, DomainError, InvalidInput, InvalidScene, NotFound, TooLarge


SCENE_ID_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,79}$")
EDIT_FILE = "edited.png"
META_FILE = "console.json"   # what the console knows about a scene beyond the task (label, note)


def check_scene_id(scene_id: str) -> str:
    if not isinstance(scene_id, str) or not SCENE_ID_RE.match(scene_id) or ".." in scene_id:
        raise NotFound(f"no scene {scene_id!r}: scene ids are letters, digits, '.', '_' and '-'",
                       field="scene_id")
    return scene_id


class SceneLibrary:
    def __init__(self, root: str | Path, max_image_megapixels: float = 12.0, cache_size: int = 8):
        self.root = Path(root).resolve()
        self.root.mkdir(parents=True, exist_ok=True)
        self.max_pixels = int(max_image_megapixels * 1e6)
        # each valid for the task.json it was built from
        self._tasks, self._models, self._objects = LRU(cache_size), LRU(cache_size), LRU(cache_size)

    # ------------------------------------------------------------------ lookup
    def path(self, scene_id: str) -> Path:
        check_scene_id(scene_id)
        p = (self.root / scene_id).resolve()
        if p.parent != self.root or not (p / TASK_FILE).is_file():
            raise NotFound(f"no scene {scene_id!r} in the library", field="scene_id")
        return p

    def exists(self, scene_id: str) -> bool:
        try:
            self.path(scene_id)
            return True
        except DomainError:
            return False

    def has_edit(self, scene_id: str) -> bool:
        return (self.path(scene_id) / EDIT_FILE).is_file()

    def info(self, scene_id: str) -> dict[str, Any]:
        p = self.path(scene_id)
        doc = json.loads((p / TASK_FILE).read_text())
        meta = {}
        if (p / META_FILE).is_file():
            try:
                meta = json.loads((p / META_FILE).read_text())
            except ValueError:
                meta = {}
        intr = doc.get("scene", {}).get("intrinsics", {})
        obj = doc.get("object")
        return {"id": scene_id, "instruction": doc.get("instruction", ""), "category": doc.get("category"),
                "label": meta.get("label") or scene_id, "note": meta.get("note"),
                "width": intr.get("width"), "height": intr.get("height"),
                "has_edit": (p / EDIT_FILE).is_file(), "has_object": obj is not None,
                "has_object_mask": bool(obj and obj.get("mask")),
                "has_ground_truth": doc.get("ground_truth") is not None,
                # a capture says where and when it was taken; a file scene says only its depth scale
                "source": meta.get("source") or "file", "captured_at": meta.get("captured_at"),
                "depth_scale": doc.get("scene", {}).get("depth_scale"), "T_world_body": meta.get("T_world_body"),
                "camera": meta.get("camera"), "recording": meta.get("recording")}

    def list(self) -> list[dict[str, Any]]:
        out = []
        for p in sorted(self.root.iterdir()):
            if p.is_dir() and (p / TASK_FILE).is_file() and SCENE_ID_RE.match(p.name):
                try:
                    out.append(self.info(p.name))
                except (ValueError, OSError, DomainError):
                    continue  # a broken folder is skipped, not fatal for the list
        return out

    def _stamp(self, scene_id: str) -> float:
        return (self.path(scene_id) / TASK_FILE).stat().st_mtime  # a new mask rewrites task.json too

    def task(self, scene_id: str) -> PlacementTask:
        """The validated task (cached; reloaded when task.json changes)."""
        p = self.path(scene_id)

        def load() -> PlacementTask:
            try:
                return load_task(p)
            except InputError as e:
                raise InvalidScene(f"scene {scene_id!r} does not load: {e}", field=e.field) from None
        return self._tasks.get(scene_id, load, self._stamp(scene_id))

    def scene_model(self, scene_id: str, scene_cfg) -> Any:
        """The scene geometry, built once per scene (an override never rebuilds it)."""
        task = self.task(scene_id)
        return self._models.get((scene_id, repr(scene_cfg)), lambda: build_scene_model(task.scene, scene_cfg),
                                self._stamp(scene_id))

    def object_geometry(self, scene_id: str, object_cfg) -> Any:
        """The held object's geometry (None without an object view), once per task.json and config:
        its cloud, normals and lowest points cost ~10 ms a job otherwise."""
        from pipeline.objects import object_geometry
        task = self.task(scene_id)
        if task.object is None:
            return None
        return self._objects.get((scene_id, repr(object_cfg)), lambda: object_geometry(task.object, object_cfg),
                                 self._stamp(scene_id))

    def image_png(self, scene_id: str, which: str) -> Path:
        p = self.path(scene_id)
        doc = json.loads((p / TASK_FILE).read_text())
        paths = {"color": ("scene", "color"), "depth": ("scene", "depth"), "object_color": ("object", "color"),
                 "object_depth": ("object", "depth"), "object_mask": ("object", "mask")}
        if which == "edited":
            f = p / EDIT_FILE
        else:
            part, key = paths[which]
            sub = doc.get(part) or {}
            if not sub.get(key):
                raise NotFound(f"scene {scene_id!r} has no {which.replace('_', ' ')} image")
            f = (p / str(sub[key])).resolve()
            if self.root not in f.parents:
                raise NotFound(f"scene {scene_id!r}: {which} path leaves the scene folder")
        if not f.is_file():
            raise NotFound(f"scene {scene_id!r} has no {which.replace('_', ' ')} image")
        return f

    # ------------------------------------------------------------------ create
    def _new_id(self, wanted: str | None) -> str:
        if wanted:
            check_scene_id(wanted)
            if (self.root / wanted).exists():
                raise Conflict(f"a scene {wanted!r} already exists: choose another scene_id", field="scene_id")
            return wanted
        return "up-" + uuid.uuid4().hex[:10]

    def _stage(self) -> Path:
        d = self.root / f".staging-{uuid.uuid4().hex}"
        d.mkdir()
        return d

    def _commit(self, staging: Path, scene_id: str, label: str | None) -> str:
        try:
            try:
                load_task(staging)
            except InputError as e:
                # an object view without a mask is accepted: it is segmented later (POST
                # /scenes/{id}/segment); everything else in the upload must load now
                doc = json.loads((staging / TASK_FILE).read_text())
                if e.field != "object.mask" or not isinstance(doc.get("object"), dict) or doc["object"].get("mask"):
                    raise
                load_frame(staging, "object")
                gt = doc.get("ground_truth")
                if gt is not None and not isinstance(gt, dict):
                    raise InputError("ground_truth", "must be an object") from None
                PlacementTask(instruction=doc.get("instruction", ""), scene=load_frame(staging, "scene"), ground_truth=gt)
        except InputError as e:
            shutil.rmtree(staging, ignore_errors=True)
            raise InvalidInput(str(e), field=e.field) from None
        except Exception as e:  # noqa: BLE001 - any decoder failure is the upload's fault
            shutil.rmtree(staging, ignore_errors=True)
            raise InvalidInput(f"the upload does not load as a task: {e}") from None
        if label:
            (staging / META_FILE).write_text(json.dumps({"label": label}))
        dest = self.root / scene_id
        try:
            staging.rename(dest)
        except OSError:
            shutil.rmtree(staging, ignore_errors=True)
            raise Conflict(f"a scene {scene_id!r} already exists", field="scene_id") from None
        return scene_id

    def check_image_bytes(self, data: bytes, field: str, kinds: tuple[str, ...]) -> None:
        """Reject before decoding: wrong container, or more pixels than the limit."""
        from PIL import Image
        if not data:
            raise InvalidInput("is empty", field=field)
        try:
            with Image.open(io.BytesIO(data)) as im:
                fmt, (w, h) = (im.format or "").upper(), im.size
        except Exception:  # noqa: BLE001 - PIL raises many types for garbage
            raise InvalidInput(f"is not a {' or '.join(kinds)} image", field=field) from None
        if fmt not in kinds:
            raise InvalidInput(f"is a {fmt or 'unknown'} file; expected {' or '.join(kinds)}", field=field)
        if w * h > self.max_pixels:
            raise TooLarge(f"is {w}x{h}: more than {self.max_pixels / 1e6:.0f} megapixels", field=field)

    def create_from_parts(self, *, scene_color: bytes, scene_depth: bytes, depth_scale: float, intrinsics: dict,
                          T_world_cam: Any, instruction: str, scene_id: str | None = None, label: str | None = None,
                          category: str | None = None, obj: dict[str, Any] | None = None) -> str:
        """Upload by parts. `obj` = {color, depth, mask (bytes), depth_scale, intrinsics, T_world_cam} or None."""
        sid = self._new_id(scene_id)
        self.check_image_bytes(scene_color, "scene_color", ("PNG", "JPEG"))
        self.check_image_bytes(scene_depth, "scene_depth", ("PNG",))
        st = self._stage()
        try:
            ext = ".jpg" if scene_color[:3] == b"\xff\xd8\xff" else ".png"
            (st / f"scene_color{ext}").write_bytes(scene_color)
            (st / "scene_depth.png").write_bytes(scene_depth)
            doc: dict[str, Any] = {"task_id": sid, "instruction": instruction or "place the object",
                                   "scene": {"color": f"scene_color{ext}", "depth": "scene_depth.png",
                                             "depth_scale": depth_scale, "intrinsics": intrinsics, "T_world_cam": T_world_cam}}
            if category:
                doc["category"] = category
            if obj is not None:
                for k, kinds in (("color", ("PNG", "JPEG")), ("depth", ("PNG",)), ("mask", ("PNG",))):
                    if obj.get(k) is not None:
                        self.check_image_bytes(obj[k], f"object_{k}", kinds)
                oext = ".jpg" if obj["color"][:3] == b"\xff\xd8\xff" else ".png"
                (st / f"object_color{oext}").write_bytes(obj["color"])
                (st / "object_depth.png").write_bytes(obj["depth"])
                od = {"color": f"object_color{oext}", "depth": "object_depth.png", "depth_scale": obj["depth_scale"],
                      "intrinsics": obj["intrinsics"], "T_world_cam": obj["T_world_cam"]}
                if obj.get("mask") is not None:
                    (st / "object_mask.png").write_bytes(obj["mask"])
                    od["mask"] = "object_mask.png"
                doc["object"] = od
            (st / TASK_FILE).write_text(json.dumps(doc))
        except DomainError:
            shutil.rmtree(st, ignore_errors=True)
            raise
        return self._commit(st, sid, label)

    def create_from_zip(self, data: bytes, scene_id: str | None = None, label: str | None = None,
                        max_unpacked: int = 200_000_000) -> str:
        """A zipped task directory (task.json at the top or in one folder)."""
        sid = self._new_id(scene_id)
        try:
            zf = zipfile.ZipFile(io.BytesIO(data))
        except zipfile.BadZipFile:
            raise InvalidInput("is not a zip file", field="task_zip") from None
        names = [i for i in zf.infolist() if not i.is_dir()]
        if len(names) > 64 or sum(i.file_size for i in names) > max_unpacked:
            raise TooLarge("the zip holds too many or too large files for one task", field="task_zip")
        tops = [n for n in names if Path(n.filename).name == TASK_FILE]
        if not tops:
            raise InvalidInput("holds no task.json", field="task_zip")
        prefix = str(Path(min(tops, key=lambda i: len(i.filename)).filename).parent)
        prefix = "" if prefix == "." else prefix + "/"
        st = self._stage()
        try:
            for i in names:
                if not i.filename.startswith(prefix):
                    continue
                rel = Path(i.filename[len(prefix):])
                if rel.is_absolute() or ".." in rel.parts or not rel.parts:
                    raise InvalidInput(f"entry {i.filename!r} leaves the task folder", field="task_zip")
                out = st / rel
                out.parent.mkdir(parents=True, exist_ok=True)
                out.write_bytes(zf.read(i))
            doc = json.loads((st / TASK_FILE).read_text())
            if not isinstance(doc, dict):
                raise InvalidInput("task.json must hold a JSON object", field="task_zip")
            doc["task_id"] = sid
            (st / TASK_FILE).write_text(json.dumps(doc))
        except DomainError:
            shutil.rmtree(st, ignore_errors=True)
            raise
        except (ValueError, OSError, zipfile.BadZipFile, RuntimeError) as e:
            shutil.rmtree(st, ignore_errors=True)
            raise InvalidInput(f"cannot unpack the task: {e}", field="task_zip") from None
        return self._commit(st, sid, label)

    def object_frame(self, scene_id: str):
        """The held object's RGB-D view, with or without a mask (for segmenting it)."""
        p = self.path(scene_id)
        if not isinstance(json.loads((p / TASK_FILE).read_text()).get("object"), dict):
            raise Conflict(f"scene {scene_id!r} has no object view to segment: upload object_color and "
                           "object_depth with the scene")
        try:
            return load_frame(p, "object")
        except InputError as e:
            raise InvalidScene(f"scene {scene_id!r}: {e}", field=e.field) from None

    def save_mask(self, scene_id: str, mask: np.ndarray) -> None:
        """Store a segmented object mask with the scene (the object view must exist)."""
        import cv2
        p = self.path(scene_id)
        doc = json.loads((p / TASK_FILE).read_text())
        if not doc.get("object"):
            raise Conflict(f"scene {scene_id!r} has no object view to attach a mask to")
        tmp = p / "object_mask.png.tmp.png"
        cv2.imwrite(str(tmp), mask.astype(np.uint8) * 255)
        tmp.replace(p / "object_mask.png")
        doc["object"]["mask"] = "object_mask.png"
        tmpj = p / "task.json.tmp"
        tmpj.write_text(json.dumps(doc))
        tmpj.replace(p / TASK_FILE)
