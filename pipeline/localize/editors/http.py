"""A self-hosted editor over plain HTTP (scripts/serve_diffusers_editor.py, or anything that
speaks the same small contract):

    POST {base_url}/edit   JSON {"image": <base64 PNG>, "prompt": str, "params": {...}}
    200 -> image/png body (header X-Aermani-Sizes: {"in_size", "proc_size", "out_size"})
           or JSON {"image": <base64 PNG>, ...}
    4xx/5xx -> JSON {"error": "..."}
"""
from __future__ import annotations

import base64
import json
from typing import Any, ClassVar

import numpy as np

from ...errors import Status
from ..calling import ProviderClient, ProviderError
from ..settings import HttpEditSettings
from .base import EditLocalizer, EditOutput, b64decode_strict, encode_async


class HttpEditLocalizer(EditLocalizer):
    name: ClassVar[str] = "http"
    settings_cls = HttpEditSettings
    settings: HttpEditSettings

    async def _edit(self, image: np.ndarray, prompt: str, pc: ProviderClient, context: dict[str, Any]) -> EditOutput:
        s = self.settings
        png = await encode_async(image)
        headers = {"Accept": "image/png, application/json"}
        if s.key():
            headers["Authorization"] = f"Bearer {s.key()}"
        body = {"image": base64.b64encode(png).decode("ascii"), "prompt": prompt, "params": dict(s.params)}
        reply = await pc.request("POST", f"{s.base_url}/edit", json=body, headers=headers, what="edit")
        ctype = reply.headers.get("content-type", "").split(";")[0].strip().lower()
        meta: dict[str, Any] = {"content_type": ctype}
        sizes = reply.headers.get("x-aermani-sizes")
        if sizes:
            try:
                meta["sizes"] = json.loads(sizes)
            except ValueError:
                meta["sizes"] = sizes[:200]
        if ctype.startswith("image/"):
            return EditOutput(image_bytes=reply.content, meta=meta)
        data = await reply.json_async("edit response")
        if isinstance(data, dict) and data.get("image"):
            meta.update({k: v for k, v in data.items() if k != "image" and isinstance(v, (str, int, float, list, dict))})
            return EditOutput(image_bytes=b64decode_strict(data["image"], f"{self.name} image"), meta=meta)
        raise ProviderError(Status.EDITOR_MALFORMED, f"{self.name}: answer is neither an image nor JSON with 'image' "
                            f"(content-type {ctype or 'missing'})")
