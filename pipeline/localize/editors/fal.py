"""fal.ai queue API: Qwen-Image-Edit, FLUX.1 Kontext [pro] and Kling image models.

submit POST {queue}/{model} -> request_id + status_url/response_url/cancel_url (use those URLs: the
status/result paths drop the model's subpath) -> poll status_url until COMPLETED -> GET
response_url -> images[0].url -> download. On our deadline the request is cancelled (PUT
cancel_url) so a slow job does not keep running and billing.
"""
from __future__ import annotations

import asyncio
import time
from typing import Any, ClassVar

import numpy as np

from ...errors import Status
from ..calling import ProviderClient, ProviderError, truncate
from ..settings import FalSettings
from .base import EditLocalizer, EditOutput, data_uri, encode_async, fetch_image_url

MODELS = {
    "qwen": "fal-ai/qwen-image-edit",
    "qwen-plus": "fal-ai/qwen-image-edit-plus",
    "qwen-2511": "fal-ai/qwen-image-edit-2511",
    "kontext": "fal-ai/flux-pro/kontext",
    "kontext-max": "fal-ai/flux-pro/kontext/max",
    "kling": "fal-ai/kling-image/o1",
}
_PENDING = {"IN_QUEUE", "IN_PROGRESS", "PENDING", "RUNNING"}


def model_input(model: str, image_ref: str, prompt: str) -> dict[str, Any]:
    """The model's input schema (docs: field names differ per model family)."""
    m = model.lower()
    if "kling" in m:
        # Kling references its inputs as @Image1 in the prompt.
        return {"prompt": "The scene image is @Image1.\n" + prompt, "image_urls": [image_ref], "num_images": 1,
                "output_format": "png"}
    if "qwen-image-edit-plus" in m or "2509" in m or "2511" in m:
        return {"prompt": prompt, "image_urls": [image_ref], "num_images": 1, "output_format": "png"}
    if "kontext" in m:
        return {"prompt": prompt, "image_url": image_ref, "num_images": 1, "output_format": "png"}
    return {"prompt": prompt, "image_url": image_ref, "num_images": 1, "output_format": "png"}


class FalEditLocalizer(EditLocalizer):
    name: ClassVar[str] = "fal"
    settings_cls = FalSettings
    settings: FalSettings

    def __init__(self, settings: FalSettings | None = None, **overrides: Any):
        m = overrides.get("model")
        if isinstance(m, str) and m in MODELS:   # short names: model="kontext"
            overrides["model"] = MODELS[m]
        super().__init__(settings, **overrides)

    def _auth(self) -> dict[str, str]:
        return {"Authorization": f"Key {self.settings.require_key(self.name)}"}

    async def _image_ref(self, png: bytes, pc: ProviderClient) -> str:
        s = self.settings
        if s.image_transport == "data_uri":
            return data_uri(png)
        init = (await pc.request("POST", s.cdn_initiate_url, json={"content_type": "image/png", "file_name": "scene.png"},
                                 headers=self._auth(), what="CDN upload initiate")).json("CDN initiate response")
        if not isinstance(init, dict) or not init.get("upload_url") or not init.get("file_url"):
            raise ProviderError(Status.EDITOR_MALFORMED, f"{self.name}: CDN initiate answer lacks upload_url/file_url")
        await pc.request("PUT", init["upload_url"], content=png, headers={"Content-Type": "image/png"}, what="CDN upload")
        return str(init["file_url"])

    async def _edit(self, image: np.ndarray, prompt: str, pc: ProviderClient, context: dict[str, Any]) -> EditOutput:
        s = self.settings
        png = await encode_async(image)
        body = model_input(s.model, await self._image_ref(png, pc), prompt)
        body.update(s.extra_input)
        sub = (await pc.request("POST", f"{s.base_url}/{s.model}", json=body, headers=self._auth(),
                                what="queue submit")).json("queue submit response")
        if not isinstance(sub, dict) or not sub.get("request_id"):
            raise ProviderError(Status.EDITOR_MALFORMED, f"{self.name}: queue submit answer has no request_id")
        rid = str(sub["request_id"])
        base = f"{s.base_url}/{s.model}/requests/{rid}"   # fallback when the URLs are absent
        status_url = sub.get("status_url") or f"{base}/status"
        response_url = sub.get("response_url") or base
        cancel_url = sub.get("cancel_url") or f"{base}/cancel"
        meta: dict[str, Any] = {"request_id": rid, "states": []}
        try:
            await self._wait(pc, status_url, meta)
        except (ProviderError, asyncio.CancelledError) as e:
            if isinstance(e, asyncio.CancelledError) or e.status == Status.EDITOR_TIMEOUT:
                await self._cancel(pc, cancel_url, meta)
            raise
        res = await pc.request("GET", response_url, headers=self._auth(), what="queue result")
        data = res.json("queue result")
        if not isinstance(data, dict):
            raise ProviderError(Status.EDITOR_MALFORMED, f"{self.name}: result is not a JSON object")
        if isinstance(data.get("response"), dict) and "images" not in data:   # some clients wrap it
            data = data["response"]
        images = data.get("images")
        if images is None and isinstance(data.get("image"), dict):
            images = [data["image"]]
        meta.update(seed=data.get("seed"), has_nsfw_concepts=data.get("has_nsfw_concepts"))
        nsfw = data.get("has_nsfw_concepts")
        if isinstance(nsfw, list) and nsfw and nsfw[0]:
            raise ProviderError(Status.EDITOR_BLOCKED, f"{self.name}: the safety checker flagged the output "
                                "(has_nsfw_concepts); rephrase or use another backend")
        if not isinstance(images, list) or not images or not isinstance(images[0], dict):
            raise ProviderError(Status.EDITOR_MALFORMED, f"{self.name}: result has no images[0] "
                                f"(keys: {', '.join(sorted(map(str, data)))})")
        img = images[0]
        meta.update(width=img.get("width"), height=img.get("height"), content_type=img.get("content_type"))
        return EditOutput(image_bytes=await fetch_image_url(pc, img.get("url")), meta=meta)

    async def _wait(self, pc: ProviderClient, status_url: str, meta: dict[str, Any]) -> None:
        s = self.settings
        while True:
            r = await pc.request("GET", status_url, headers=self._auth(), ok_codes=(202,), what="queue status")
            st = r.json("queue status")
            state = str(st.get("status", "")).upper() if isinstance(st, dict) else ""
            if not meta["states"] or meta["states"][-1] != state:
                meta["states"].append(state)
            pc.progress = f"queue state {state}"
            if state == "COMPLETED":
                if isinstance(st, dict) and st.get("error"):
                    raise ProviderError(Status.EDITOR_ERROR, f"{self.name}: the job failed: {truncate(st['error'], 300)}")
                return
            if state not in _PENDING:
                raise ProviderError(Status.EDITOR_MALFORMED if not state else Status.EDITOR_ERROR,
                                    f"{self.name}: unexpected queue status {state or '(none)'!r}")
            if pc.remaining_s() <= s.poll_interval_s:
                raise pc.timeout_error("waiting in the queue")
            await asyncio.sleep(s.poll_interval_s)

    async def _cancel(self, pc: ProviderClient, cancel_url: str, meta: dict[str, Any]) -> None:
        """Best effort, a few seconds at most, even though our deadline has passed."""
        pc.deadline = max(pc.deadline, time.monotonic() + 3.0)
        try:
            await asyncio.wait_for(pc.request("PUT", cancel_url, headers=self._auth(), retry=False,
                                              ok_codes=(400, 404, 409), what="queue cancel"), 3.0)
            meta["cancelled"] = True
        except BaseException:  # noqa: BLE001 - cancellation is a courtesy; the original error matters
            meta["cancelled"] = False


def _preset(model: str):
    def make(**config: Any) -> FalEditLocalizer:
        config.setdefault("model", model)
        return FalEditLocalizer(**config)
    return make


qwen_image_edit = _preset(MODELS["qwen"])
qwen_image_edit_plus = _preset(MODELS["qwen-plus"])
flux_kontext = _preset(MODELS["kontext"])
kling = _preset(MODELS["kling"])
