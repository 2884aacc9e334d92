"""Segmenting the held object in a scene's object view, and storing the mask with the scene."""
from __future__ import annotations

import asyncio
from typing import Any

from .domain_errors import InvalidInput
from .scenes import SceneLibrary


async def segment_object(scenes: SceneLibrary, scene_id: str, body) -> dict[str, Any]:
    """`body`: a SegmentRequest (backend, points, box, text, save). Returns the SegmentResponse fields."""
    from pipeline.errors import InputError
    from pipeline.segment import SegmentPrompt, available_segmenters, get_segmenter
    frame = await asyncio.to_thread(scenes.object_frame, scene_id)
    if body.backend not in available_segmenters():
        raise InvalidInput(f"unknown segmenter {body.backend!r}; available: {', '.join(available_segmenters())}",
                           field="backend")
    try:
        prompt = SegmentPrompt(points=[tuple(p) for p in body.points], box=tuple(body.box) if body.box else None,
                               text=body.text)
        res = await get_segmenter(body.backend).segment(frame, prompt)
    except InputError as e:
        raise InvalidInput(str(e), field=e.field) from None
    saved = False
    if res.ok and body.save:
        await asyncio.to_thread(scenes.save_mask, scene_id, res.mask)
        saved = True
    return {"scene_id": scene_id, "status": str(res.status), "message": res.message, "backend": res.backend,
            "score": res.score, "saved": saved, "mask_pixels": int(res.mask.sum()) if res.mask is not None else 0,
            "mask_url": f"/api/v1/scenes/{scene_id}/images/object_mask.png" if saved else None,
            "overlay_url": f"/api/v1/scenes/{scene_id}/images/object_mask_overlay.png" if saved else None,
            "timings_ms": {k: round(float(v), 2) for k, v in (res.timings_ms or {}).items()}}
