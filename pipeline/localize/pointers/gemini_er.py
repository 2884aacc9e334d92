"""Gemini Robotics-ER pointing: generateContent, answer [{"point": [y, x], "label": ..}] in 0-1000."""
from __future__ import annotations

import base64
from typing import Any, ClassVar

from ...errors import Status
from ..calling import ProviderClient, ProviderError
from ..editors.gemini import SAFETY_FINISH, candidate_parts, first_candidate, gemini_url
from ..settings import GeminiERSettings
from .base import PointLocalizer
from .parsing import parse_gemini_points


class GeminiERPointLocalizer(PointLocalizer):
    name: ClassVar[str] = "gemini-er"
    settings_cls = GeminiERSettings
    settings: GeminiERSettings
    parse = staticmethod(parse_gemini_points)

    def prompt(self, instruction: str) -> str:
        return ("Point to the single best spot on a surface where the object should be placed according to this "
                f"instruction: {instruction}\n"
                'The answer should follow the json format: [{"point": <point>, "label": <label1>}, ...]. '
                "The points are in [y, x] format normalized to 0-1000. "
                "If no suitable spot is found, return an empty JSON list [].")

    def build_body(self, png: bytes, prompt: str) -> dict[str, Any]:
        s = self.settings
        cfg: dict[str, Any] = {"temperature": s.temperature}
        if s.thinking_budget is not None:
            cfg["thinkingConfig"] = {"thinkingBudget": s.thinking_budget}
        return {"contents": [{"role": "user", "parts": [
                    {"inline_data": {"mime_type": "image/png", "data": base64.b64encode(png).decode("ascii")}},
                    {"text": prompt}]}],
                "generationConfig": cfg}

    async def _ask(self, png: bytes, prompt: str, pc: ProviderClient) -> tuple[str, dict[str, Any]]:
        s = self.settings
        reply = await pc.request("POST", gemini_url(s.base_url, s.model), json=self.build_body(png, prompt),
                                 headers={"x-goog-api-key": s.require_key(self.name)}, what="generateContent")
        data = await reply.json_async("generateContent response")
        cand = first_candidate(data, self.name)
        texts = [str(p["text"]) for p in candidate_parts(cand) if isinstance(p.get("text"), str) and not p.get("thought")]
        finish = cand.get("finishReason")
        if not texts:
            if finish in SAFETY_FINISH:
                raise ProviderError(Status.EDITOR_BLOCKED, f"{self.name}: the model refused (finishReason={finish})")
            raise ProviderError(Status.EDITOR_MALFORMED, f"{self.name}: response has no text part (finishReason={finish})")
        return "".join(texts), {"finish_reason": finish, "usage": data.get("usageMetadata")}
