"""Replicate predictions API: FLUX.1 Kontext [pro] and Qwen-Image-Edit-Plus.

POST /v1/models/{owner}/{name}/predictions with `Prefer: wait=N` (the call is held up to N s);
an unfinished prediction (starting/processing) is polled at urls.get, and cancelled at urls.cancel
when our deadline passes. Output is one URI (Kontext) or a list of URIs (Qwen).
"""
from __future__ import annotations

import asyncio
import time
from typing import Any, ClassVar

import numpy as np

from ...errors import Status
from ..calling import ProviderClient, ProviderError, truncate
from ..settings import ReplicateSettings
from .base import EditLocalizer, EditOutput, data_uri, encode_async, encode_image, fetch_image_url

MODELS = {"kontext": "black-forest-labs/flux-kontext-pro", "qwen-plus": "qwen/qwen-image-edit-plus",
          "kontext-max": "black-forest-labs/flux-kontext-max"}
_PENDING = {"starting", "processing", "queued"}
_DATA_URI_MAX_BYTES = 1 << 20   # Replicate recommends data URIs below 1 MB


def model_input(model: str, image_ref: str, prompt: str) -> dict[str, Any]:
    if "qwen" in model.lower():
        # png, not the default webp: lossy compression smears a small dot.
        return {"prompt": prompt, "image": [image_ref], "aspect_ratio": "match_input_image", "output_format": "png"}
    return {"prompt": prompt, "input_image": image_ref, "aspect_ratio": "match_input_image", "output_format": "png",
            "safety_tolerance": 2}


def _blocked(error: str) -> bool:
    low = error.lower()
    return any(w in low for w in ("nsfw", "sensitive", "e005", "safety", "content moderation", "flagged"))


class ReplicateEditLocalizer(EditLocalizer):
    name: ClassVar[str] = "replicate"
    settings_cls = ReplicateSettings
    settings: ReplicateSettings

    def __init__(self, settings: ReplicateSettings | None = None, **overrides: Any):
        m = overrides.get("model")
        if isinstance(m, str) and m in MODELS:
            overrides["model"] = MODELS[m]
        super().__init__(settings, **overrides)

    def _auth(self) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.settings.require_key(self.name)}"}

    async def _edit(self, image: np.ndarray, prompt: str, pc: ProviderClient, context: dict[str, Any]) -> EditOutput:
        s = self.settings
        png = await encode_async(image)
        ref = data_uri(png) if len(png) <= _DATA_URI_MAX_BYTES else \
            data_uri(await asyncio.to_thread(encode_image, image, "jpeg"), "image/jpeg")
        body = {"input": {**model_input(s.model, ref, prompt), **s.extra_input}}
        wait_s = max(1, min(s.prefer_wait_s, int(pc.remaining_s()) - 1))
        pred = (await pc.request("POST", f"{s.base_url}/v1/models/{s.model}/predictions", json=body,
                                 headers={**self._auth(), "Prefer": f"wait={wait_s}"},
                                 what="create prediction")).json("prediction")
        meta: dict[str, Any] = {"states": []}
        try:
            pred = await self._until_done(pc, pred, meta)
        except (ProviderError, asyncio.CancelledError) as e:
            if isinstance(e, asyncio.CancelledError) or e.status == Status.EDITOR_TIMEOUT:
                await self._cancel(pc, meta)
            raise
        out = pred.get("output")
        url = out[0] if isinstance(out, list) and out else out
        meta["metrics"] = pred.get("metrics")
        return EditOutput(image_bytes=await fetch_image_url(pc, url), meta=meta)

    async def _until_done(self, pc: ProviderClient, pred: Any, meta: dict[str, Any]) -> dict[str, Any]:
        s = self.settings
        while True:
            if not isinstance(pred, dict):
                raise ProviderError(Status.EDITOR_MALFORMED, f"{self.name}: prediction is not a JSON object")
            state = str(pred.get("status", "")).lower()
            meta.setdefault("id", pred.get("id"))
            urls = pred.get("urls") if isinstance(pred.get("urls"), dict) else {}
            meta["cancel_url"] = urls.get("cancel") or meta.get("cancel_url")
            if not meta["states"] or meta["states"][-1] != state:
                meta["states"].append(state)
            pc.progress = f"prediction status {state}"
            if state == "succeeded":
                return pred
            if state in ("failed", "canceled", "aborted"):
                err = truncate(pred.get("error") or "(no error message)", 300)
                st = Status.EDITOR_BLOCKED if _blocked(err) else Status.EDITOR_ERROR
                raise ProviderError(st, f"{self.name}: prediction {state}: {err}")
            if state not in _PENDING:
                raise ProviderError(Status.EDITOR_MALFORMED, f"{self.name}: unexpected prediction status {state or '(none)'!r}")
            get_url = urls.get("get") or (f"{s.base_url}/v1/predictions/{pred['id']}" if pred.get("id") else None)
            if not get_url:
                raise ProviderError(Status.EDITOR_MALFORMED, f"{self.name}: unfinished prediction without urls.get or id")
            if pc.remaining_s() <= s.poll_interval_s:
                raise pc.timeout_error("waiting for the prediction")
            await asyncio.sleep(s.poll_interval_s)
            pred = (await pc.request("GET", get_url, headers=self._auth(), what="get prediction")).json("prediction")

    async def _cancel(self, pc: ProviderClient, meta: dict[str, Any]) -> None:
        url = meta.get("cancel_url") or (f"{self.settings.base_url}/v1/predictions/{meta['id']}/cancel" if meta.get("id") else None)
        if not url:
            return
        pc.deadline = max(pc.deadline, time.monotonic() + 3.0)
        try:
            await asyncio.wait_for(pc.request("POST", url, headers=self._auth(), retry=False, what="cancel"), 3.0)
            meta["cancelled"] = True
        except BaseException:  # noqa: BLE001 - a courtesy; keep the original error
            meta["cancelled"] = False


def _preset(model: str):
    def make(**config: Any) -> ReplicateEditLocalizer:
        config.setdefault("model", model)
        return ReplicateEditLocalizer(**config)
    return make


flux_kontext_pro = _preset(MODELS["kontext"])
qwen_image_edit_plus = _preset(MODELS["qwen-plus"])
