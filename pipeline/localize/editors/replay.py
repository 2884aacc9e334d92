"""Replay stored edits: a paid run's edited images, re-scored for free.

A replay folder holds `<task_id>.png` (the edited image in the input's framing, as saved from
`evidence["edited_image"]`) and optionally `<task_id>.json` (the original result, for provenance).
"""
from __future__ import annotations

import asyncio
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from ...errors import InputError, Status
from ..base import LocalizationResult
from ..calling import ProviderError
from ..marker import MarkerConfig, detect_marker
from .base import check_input_image, decode_image, encode_image

_EXTS = (".png", ".jpg", ".jpeg", ".webp")


def _safe_task_id(task_id: Any) -> str:
    tid = str(task_id)
    if not tid or tid in (".", "..") or "/" in tid or "\\" in tid or "\x00" in tid:
        raise InputError("task_id", f"{tid!r} is not usable as a file name")
    return tid


class ReplayLocalizer:
    name = "replay"

    def __init__(self, folder: str | Path | None = None, model_id: str | None = None,
                 max_image_megapixels: float = 40.0, marker_config: MarkerConfig | None = None):
        if folder is None:
            raise InputError("replay.folder", "the replay backend needs folder=<a replay folder of <task_id>.png files>")
        self.folder = Path(folder)
        self.model_id = model_id
        self.max_pixels = int(max_image_megapixels * 1e6)
        self.marker_config = marker_config or MarkerConfig()

    def _find(self, tid: str) -> Path | None:
        for ext in _EXTS:
            p = self.folder / f"{tid}{ext}"
            if p.is_file():
                return p
        return None

    async def localize(self, image_rgb: np.ndarray, instruction: str, **context: Any) -> LocalizationResult:
        t0 = time.perf_counter()
        image = check_input_image(image_rgb)
        if context.get("task_id") is None:
            raise InputError("task_id", "the replay backend needs task_id=... to find the recorded edit")
        tid = _safe_task_id(context["task_id"])
        path = self._find(tid)
        model_id = self.model_id
        meta: dict[str, Any] = {"replay_file": str(path) if path else None}

        def fail(status: Status, msg: str) -> LocalizationResult:
            return LocalizationResult(None, status, self.name, model_id, msg,
                                      {"total": (time.perf_counter() - t0) * 1e3}, {"provider_meta": meta})

        if path is None:
            return fail(Status.EDITOR_ERROR, f"replay: no recorded edit for task {tid!r} in {self.folder} "
                                             f"(expected {tid}.png)")
        side = path.with_suffix(".json")
        if side.is_file():
            try:
                rec = json.loads(side.read_text())
                meta["recorded"] = {k: rec.get(k) for k in ("backend", "model_id", "status", "pixel")}
                model_id = model_id or rec.get("model_id")
            except (OSError, ValueError):
                meta["recorded"] = "unreadable"
        try:
            data = await asyncio.to_thread(path.read_bytes)
            edited = await asyncio.to_thread(decode_image, data, max_pixels=self.max_pixels, what=f"replay file {path.name}")
            det = await asyncio.to_thread(detect_marker, image, edited, self.marker_config)
        except ProviderError as e:
            return fail(e.status, e.message)
        except OSError as e:
            return fail(Status.EDITOR_ERROR, f"replay: cannot read {path}: {e.strerror or e}")
        except InputError as e:
            return fail(Status.EDITOR_MALFORMED, f"replay: {path.name} rejected: {e}")
        return LocalizationResult(det.pixel, det.status, self.name, model_id, det.message,
                                  {"detect": det.timings_ms.get("total", 0.0), "total": (time.perf_counter() - t0) * 1e3},
                                  {"edited_image": edited, "detection": det.summary(), "provider_meta": meta})


def save_replay(result: LocalizationResult, folder: str | Path, task_id: str) -> Path | None:
    """Store result.evidence["edited_image"] as <folder>/<task_id>.png (+ <task_id>.json with the
    result's JSON). Returns the PNG path, or None when the result has no edited image (pointers,
    failed calls): the sidecar JSON is still written so the failure is on record."""
    tid = _safe_task_id(task_id)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"{tid}.json").write_text(json.dumps(result.to_json(), indent=1, default=str))
    img = result.evidence.get("edited_image")
    if not isinstance(img, np.ndarray):
        return None
    path = folder / f"{tid}.png"
    tmp = path.with_suffix(".png.tmp")
    tmp.write_bytes(encode_image(check_input_image(img, "edited_image")))
    tmp.replace(path)   # atomic: a crashed run never leaves a half-written replay image
    return path
