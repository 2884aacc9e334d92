"""Shared machinery of the pointing backends: ask a VLM for a point, parse, map to pixels.

Several points are clustered: one dominant cluster gives its median; points spread over the
scene are ambiguous_marker (listed in the message), an explicit empty answer is no_marker.
"""
from __future__ import annotations

import asyncio
import logging
import time
from typing import Any, Callable, ClassVar

import numpy as np

from ...errors import InputError, Status
from ..base import LocalizationResult
from ..calling import ProviderClient, ProviderError, Redactor, limiter, truncate
from ..consensus import cluster_points, summarise_clusters
from ..editors.base import check_input_image, data_uri, encode_async
from ..settings import BackendSettings, make_settings
from .parsing import AnswerFormatError

log = logging.getLogger("aermani.localize")


class PointLocalizer:
    name: ClassVar[str] = "pointer"
    settings_cls: ClassVar[type[BackendSettings]] = BackendSettings
    # (x, y) normalised parser; pixel answers (values > 1) are rejected as out of range
    parse: ClassVar[Callable[[str], list[tuple[float, float]]]]
    merge_radius_frac: ClassVar[float] = 0.04     # of the image diagonal
    min_share: ClassVar[float] = 0.6               # dominant cluster's share of the points

    def __init__(self, settings: BackendSettings | None = None, *, transport: Any = None,
                 merge_radius_frac: float | None = None, **overrides: Any):
        self.settings = make_settings(self.settings_cls, settings, overrides)
        self.transport = transport
        if merge_radius_frac is not None:
            self.merge_radius_frac = merge_radius_frac
        self.redact = Redactor(self.settings.key())

    @property
    def model_id(self) -> str:
        return self.settings.model

    def prompt(self, instruction: str) -> str:  # pragma: no cover - abstract
        raise NotImplementedError

    async def _ask(self, png: bytes, prompt: str, pc: ProviderClient) -> tuple[str, dict[str, Any]]:  # pragma: no cover
        raise NotImplementedError

    def _result(self, pixel, status, message, t0, evidence, timings=None) -> LocalizationResult:
        t = dict(timings or {})
        t["total"] = (time.perf_counter() - t0) * 1e3
        return LocalizationResult(pixel, status, self.name, self.model_id, self.redact(message), t, evidence)

    async def localize(self, image_rgb: np.ndarray, instruction: str, **context: Any) -> LocalizationResult:
        t0 = time.perf_counter()
        image = check_input_image(image_rgb)
        if not isinstance(instruction, str) or not instruction.strip():
            raise InputError("instruction", "must be a non-empty string")
        prompt = self.prompt(" ".join(instruction.split()))
        s = self.settings
        h, w = image.shape[:2]
        evidence: dict[str, Any] = {"prompt": prompt}
        try:
            png = await encode_async(image)
            pc = ProviderClient(backend=self.name, deadline=time.monotonic() + s.timeout_s, timeout_s=s.timeout_s, redact=self.redact,
                                key_env=" or ".join(s.key_env_names), max_retries=s.max_retries,
                                backoff_base_s=s.backoff_base_s, backoff_max_s=s.backoff_max_s,
                                max_retry_after_s=s.max_retry_after_s,
                                max_response_bytes=int(s.max_response_mb * (1 << 20)), transport=self.transport)
            async with limiter(f"{self.name}|{s.base_url}", s.max_concurrency):
                t_call = time.perf_counter()
                async with asyncio.timeout(s.timeout_s + 5.0):
                    async with pc:
                        text, meta = await self._ask(png, prompt, pc)
                timings = {"provider": (time.perf_counter() - t_call) * 1e3}
            meta["attempts"] = pc.attempts
            evidence.update(raw_answer=self.redact(text)[:4000], provider_meta=meta)
        except ProviderError as e:
            return self._result(None, e.status, e.message, t0, evidence)
        except TimeoutError:
            return self._result(None, Status.EDITOR_TIMEOUT, f"{self.name}: no answer within timeout_s={s.timeout_s:g} s", t0, evidence)
        except Exception as e:  # never let a provider's misbehaviour escape
            return self._result(None, Status.EDITOR_ERROR, f"{self.name}: unexpected {type(e).__name__}: {truncate(e, 200)}", t0, evidence)

        try:
            norm = type(self).parse(text)
        except AnswerFormatError as e:
            return self._result(None, Status.EDITOR_MALFORMED, f"{self.name}: could not read the answer ({e}): "
                                f"{truncate(text, 200)!r}", t0, evidence, timings)
        if not norm:
            return self._result(None, Status.NO_MARKER, f"{self.name}: the model found no placement point "
                                f"(answer: {truncate(text, 120)!r}); retry or click the point", t0, evidence, timings)
        # 2% slack: models answer 1000 or 100 for the last row/column
        inside = [(x, y) for x, y in norm if -0.02 <= x <= 1.02 and -0.02 <= y <= 1.02]
        if not inside:
            return self._result(None, Status.EDITOR_MALFORMED, f"{self.name}: every point lies outside the image "
                                f"({norm[:3]}...)", t0, evidence, timings)
        px = np.array([(min(max(x, 0.0), 1.0) * (w - 1), min(max(y, 0.0), 1.0) * (h - 1)) for x, y in inside])
        radius = self.merge_radius_frac * float(np.hypot(w, h))
        clusters = cluster_points(px, radius)
        info = summarise_clusters(px, clusters)
        evidence.update(points_px=np.round(px, 2).tolist(), clusters=info, dropped_points=len(norm) - len(inside))
        best = info[0]
        if len(clusters) > 1 and best["size"] < self.min_share * len(px):
            where = ", ".join(f"({c['pixel'][0]:.0f}, {c['pixel'][1]:.0f})" for c in info[:4])
            return self._result(None, Status.AMBIGUOUS_MARKER, f"{self.name}: {len(px)} points in {len(info)} separate "
                                f"places ({where}); click the point or retry", t0, evidence, timings)
        u, v = best["pixel"]
        return self._result((u, v), Status.OK, f"{self.name}: point at ({u:.1f}, {v:.1f})"
                            + (f" (median of {best['size']} points)" if best["size"] > 1 else ""), t0, evidence, timings)


class ChatPointLocalizer(PointLocalizer):
    """A pointing model behind an OpenAI-compatible /v1/chat/completions endpoint (vLLM, SGLang)."""

    async def _ask(self, png: bytes, prompt: str, pc: ProviderClient) -> tuple[str, dict[str, Any]]:
        s = self.settings
        body = {"model": s.model, "temperature": getattr(s, "temperature", 0.0), "max_tokens": getattr(s, "max_tokens", 512),
                "messages": [{"role": "user", "content": [
                    {"type": "image_url", "image_url": {"url": data_uri(png)}},
                    {"type": "text", "text": prompt}]}]}
        headers = {"Authorization": f"Bearer {s.key()}"} if s.key() else {}
        data = (await pc.request("POST", f"{s.base_url}/v1/chat/completions", json=body, headers=headers,
                                 what="chat completion")).json("chat completion")
        try:
            msg = data["choices"][0]["message"]
            content = msg.get("content")
        except (KeyError, IndexError, TypeError, AttributeError):
            raise ProviderError(Status.EDITOR_MALFORMED, f"{self.name}: response has no choices[0].message") from None
        if isinstance(content, list):   # content parts
            content = "".join(p.get("text", "") for p in content if isinstance(p, dict))
        if not isinstance(content, str):
            raise ProviderError(Status.EDITOR_MALFORMED, f"{self.name}: choices[0].message.content is not text")
        return content, {"finish_reason": data["choices"][0].get("finish_reason"), "usage": data.get("usage")}
