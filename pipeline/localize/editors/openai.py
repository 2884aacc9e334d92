"""OpenAI Images edits (gpt-image-1 family), multipart/form-data.

GPT image models produce only 1024x1024, 1536x1024 or 1024x1536, so we pad (or centre-crop) the
scene to the nearest of those aspects and resize it to that exact size ourselves: the mapping back
to the input grid stays in our hands instead of depending on how `size=auto` re-frames.
"""
from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from ...errors import Status
from ..calling import ProviderClient, ProviderError
from ..settings import OpenAISettings
from .base import EditLocalizer, EditOutput, Framing, encode_async, fetch_image_url, frame_to_aspect

SIZES = {(1024, 1024): 1.0, (1536, 1024): 1.5, (1024, 1536): 1024 / 1536}


def pick_size(w: int, h: int) -> tuple[int, int]:
    a = np.log(w / h)
    return min(SIZES, key=lambda s: abs(np.log(SIZES[s]) - a))


class OpenAIEditLocalizer(EditLocalizer):
    name: ClassVar[str] = "openai"
    settings_cls = OpenAISettings
    settings: OpenAISettings

    def _framing(self, image: np.ndarray) -> tuple[np.ndarray, Framing]:
        size = pick_size(image.shape[1], image.shape[0])
        return frame_to_aspect(image, size[0] / size[1], self.settings.fit, send_size=size)

    def form_fields(self, image: np.ndarray) -> dict[str, str]:
        s = self.settings
        fields = {"model": s.model, "n": "1", "size": f"{image.shape[1]}x{image.shape[0]}", "output_format": "png"}
        if s.quality:
            fields["quality"] = s.quality
        # input_fidelity exists for gpt-image-1 / 1.5, not for the mini model (docs).
        if s.input_fidelity and "mini" not in s.model:
            fields["input_fidelity"] = s.input_fidelity
        return fields

    async def _edit(self, image: np.ndarray, prompt: str, pc: ProviderClient, context: dict[str, Any]) -> EditOutput:
        s = self.settings
        png = await encode_async(image)
        fields = self.form_fields(image)
        fields["prompt"] = prompt
        reply = await pc.request("POST", f"{s.base_url}/v1/images/edits", data=fields,
                                 files={"image": ("scene.png", png, "image/png")},
                                 headers={"Authorization": f"Bearer {s.require_key(self.name)}"}, what="images/edits")
        data = await reply.json_async("images/edits response")
        items = data.get("data") if isinstance(data, dict) else None
        if not isinstance(items, list) or not items or not isinstance(items[0], dict):
            raise ProviderError(Status.EDITOR_MALFORMED, f"{self.name}: response has no data[0] "
                                f"(keys: {', '.join(sorted(map(str, data))) if isinstance(data, dict) else type(data).__name__})")
        item = items[0]
        meta = {"size_requested": fields["size"], "usage": data.get("usage"),
                "revised_prompt": item.get("revised_prompt")}
        if isinstance(item.get("b64_json"), str) and item["b64_json"]:
            return EditOutput(image_b64=item["b64_json"], meta=meta)
        if item.get("url"):  # DALL-E style answer; tolerated for compatible gateways
            return EditOutput(image_bytes=await fetch_image_url(pc, item["url"]), meta=meta)
        raise ProviderError(Status.EDITOR_MALFORMED, f"{self.name}: data[0] has neither b64_json nor url")
