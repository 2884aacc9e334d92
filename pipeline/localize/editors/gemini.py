"""Gemini API image editing ("Nano Banana" / "Nano Banana Pro") over generateContent.

Request: the scene as inline PNG + the structured prompt, responseModalities IMAGE, the supported
aspect ratio nearest the input (padding the input when none matches). Response: the last
non-thought inline image part (Gemini 3 Pro streams up to two draft "thought" images first).
Safety refusals arrive as HTTP 200 without an image: finishReason / promptFeedback.blockReason.
"""
from __future__ import annotations

import base64
from typing import Any, ClassVar

import numpy as np

from ...errors import Status
from ..calling import ProviderClient, ProviderError, truncate
from ..settings import GeminiSettings
from .base import EditLocalizer, EditOutput, Framing, encode_async, frame_to_aspect, nearest_aspect

ASPECT_RATIOS = {"1:1": 1.0, "2:3": 2 / 3, "3:2": 1.5, "3:4": 0.75, "4:3": 4 / 3, "4:5": 0.8, "5:4": 1.25,
                 "9:16": 9 / 16, "16:9": 16 / 9, "21:9": 21 / 9}
# finishReason values that mean "refused on safety/policy grounds" (docs + litellm #28989).
SAFETY_FINISH = {"IMAGE_SAFETY", "IMAGE_PROHIBITED_CONTENT", "IMAGE_OTHER", "NO_IMAGE", "IMAGE_RECITATION",
                 "PROHIBITED_CONTENT", "SAFETY", "RECITATION", "BLOCKLIST", "SPII"}
_ASPECT_TOL = 0.01  # relative; closer than this to a supported ratio -> send unpadded


def gemini_url(base_url: str, model: str) -> str:
    model = model.removeprefix("models/")
    return f"{base_url}/v1beta/models/{model}:generateContent"


def inline_part(data: bytes, mime: str = "image/png") -> dict[str, Any]:
    return {"inline_data": {"mime_type": mime, "data": base64.b64encode(data).decode("ascii")}}


def first_candidate(data: Any, backend: str) -> dict[str, Any]:
    """candidates[0], or the right ProviderError for a prompt block / missing candidates."""
    if not isinstance(data, dict):
        raise ProviderError(Status.EDITOR_MALFORMED, f"{backend}: response is not a JSON object")
    fb = data.get("promptFeedback") or {}
    if isinstance(fb, dict) and fb.get("blockReason"):
        raise ProviderError(Status.EDITOR_BLOCKED, f"{backend}: the prompt was blocked "
                            f"(promptFeedback.blockReason={fb.get('blockReason')}"
                            + (f": {truncate(fb.get('blockReasonMessage'), 200)}" if fb.get("blockReasonMessage") else "")
                            + ") - rephrase the instruction or use another backend")
    cands = data.get("candidates")
    if not isinstance(cands, list) or not cands or not isinstance(cands[0], dict):
        raise ProviderError(Status.EDITOR_MALFORMED, f"{backend}: response has no candidates "
                            f"(keys: {', '.join(sorted(map(str, data))) or 'none'})")
    return cands[0]


def candidate_parts(cand: dict[str, Any]) -> list[dict[str, Any]]:
    content = cand.get("content") or {}
    parts = content.get("parts") if isinstance(content, dict) else None
    return [p for p in parts if isinstance(p, dict)] if isinstance(parts, list) else []


class GeminiEditLocalizer(EditLocalizer):
    name: ClassVar[str] = "gemini"
    settings_cls = GeminiSettings
    settings: GeminiSettings

    def _aspect(self, image: np.ndarray) -> tuple[str, float]:
        if self.settings.aspect_ratio:
            r = self.settings.aspect_ratio
            if r not in ASPECT_RATIOS:
                from ...errors import InputError
                raise InputError("gemini.aspect_ratio", f"{r!r} is not one of {', '.join(ASPECT_RATIOS)}")
            return r, ASPECT_RATIOS[r]
        return nearest_aspect(image.shape[1], image.shape[0], ASPECT_RATIOS)

    def _framing(self, image: np.ndarray) -> tuple[np.ndarray, Framing] | None:
        _, ratio = self._aspect(image)
        if abs(image.shape[1] / image.shape[0] / ratio - 1.0) <= _ASPECT_TOL:
            return None
        # No supported ratio matches: pad, so the model never has to re-frame (crop) the scene.
        return frame_to_aspect(image, ratio, "pad")

    def build_body(self, png: bytes, prompt: str, image: np.ndarray) -> dict[str, Any]:
        ratio_name, _ = self._aspect(image)
        image_config: dict[str, Any] = {"aspectRatio": ratio_name}
        size = self.settings.image_size
        if size:
            image_config["imageSize"] = size.upper()   # the API wants an uppercase K
        return {"contents": [{"role": "user", "parts": [inline_part(png), {"text": prompt}]}],
                "generationConfig": {"responseModalities": ["IMAGE"], "imageConfig": image_config}}

    async def _edit(self, image: np.ndarray, prompt: str, pc: ProviderClient, context: dict[str, Any]) -> EditOutput:
        s = self.settings
        png = await encode_async(image)
        body = self.build_body(png, prompt, image)
        reply = await pc.request("POST", gemini_url(s.base_url, s.model), json=body,
                                 headers={"x-goog-api-key": s.require_key(self.name)}, what="generateContent")
        data = await reply.json_async("generateContent response")
        cand = first_candidate(data, self.name)
        parts = candidate_parts(cand)
        images = [p for p in parts if not p.get("thought") and isinstance(p.get("inlineData") or p.get("inline_data"), dict)]
        n_thought = sum(1 for p in parts if p.get("thought"))
        finish = cand.get("finishReason")
        meta = {"finish_reason": finish, "thought_parts": n_thought,
                "text": truncate(" ".join(str(p["text"]) for p in parts if isinstance(p.get("text"), str) and not p.get("thought")), 300),
                "usage": data.get("usageMetadata"), "model_version": data.get("modelVersion"),
                "aspect_ratio": body["generationConfig"]["imageConfig"]["aspectRatio"]}
        if not images:
            why = f"finishReason={finish}" + (f": {truncate(cand.get('finishMessage'), 200)}" if cand.get("finishMessage") else "")
            if finish in SAFETY_FINISH:
                raise ProviderError(Status.EDITOR_BLOCKED, f"{self.name}: no image, the model refused ({why}) - "
                                    "rephrase the instruction, retry, or use another backend")
            said = f"; it said: {meta['text']!r}" if meta["text"] else ""
            raise ProviderError(Status.EDITOR_ERROR if finish else Status.EDITOR_MALFORMED,
                                f"{self.name}: response has no image ({why}){said}")
        inline = images[-1].get("inlineData") or images[-1].get("inline_data")
        mime = inline.get("mimeType") or inline.get("mime_type")
        meta["mime_type"] = mime
        data_b64 = inline.get("data")
        if not isinstance(data_b64, str):
            raise ProviderError(Status.EDITOR_MALFORMED, f"{self.name}: image part has no base64 data")
        return EditOutput(image_b64=data_b64, meta=meta)


def nano_banana_pro(**config: Any) -> GeminiEditLocalizer:
    config.setdefault("model", "gemini-3-pro-image-preview")
    return GeminiEditLocalizer(**config)


def nano_banana(**config: Any) -> GeminiEditLocalizer:
    config.setdefault("model", "gemini-2.5-flash-image")
    return GeminiEditLocalizer(**config)
