"""`sam-http`: a client of a self-hosted segmentation server (scripts/serve_sam.py, or anything that
speaks its contract: POST {url}/segment JSON {image, points, labels, box, text, params} ->
JSON {status, message, mask: base64 PNG, score, model, size}).

Settings from keyword arguments or the environment: url (AERMANI_SAM_URL), api_key
(AERMANI_SAM_API_KEY, sent as a bearer token), timeout_s (AERMANI_SAM_TIMEOUT_S, default 60),
retries on connection errors and 502/503/504 (AERMANI_SAM_RETRIES, default 2).
"""
from __future__ import annotations

import asyncio
import base64
import binascii
import os
import time
from typing import Any, ClassVar

import numpy as np

from ..errors import Status
from ..geometry import RGBDFrame
from .base import SegmentationResult, SegmentPrompt, failure
from .sam import check_prompt_on_frame

_STATUSES = {s.value: s for s in (Status.OK, Status.NO_OBJECT, Status.AMBIGUOUS_OBJECT, Status.BAD_PROMPT)}


class SamHttpSegmenter:
    name: ClassVar[str] = "sam-http"

    def __init__(self, url: str | None = None, api_key: str | None = None, timeout_s: float | str | None = None,
                 retries: int | str | None = None, text_threshold: float | str | None = None):
        self.url = (url or os.environ.get("AERMANI_SAM_URL", "")).strip().rstrip("/")
        self.api_key = api_key or os.environ.get("AERMANI_SAM_API_KEY") or None
        self.timeout_s = float(timeout_s or os.environ.get("AERMANI_SAM_TIMEOUT_S") or 60.0)
        self.retries = int(retries if retries is not None else os.environ.get("AERMANI_SAM_RETRIES", 2))
        self.text_threshold = None if text_threshold is None else float(text_threshold)

    def __repr__(self) -> str:   # never the key
        return f"SamHttpSegmenter(url={self.url!r}, timeout_s={self.timeout_s})"

    async def segment(self, frame: RGBDFrame, prompt: SegmentPrompt) -> SegmentationResult:
        import httpx
        t0 = time.perf_counter()
        if not self.url:
            return failure(self.name, Status.SEGMENTER_ERROR, "sam-http needs the server's URL: set AERMANI_SAM_URL "
                           "(e.g. http://gpu-box:8766, scripts/serve_sam.py) or pass url=")
        bad = check_prompt_on_frame(prompt, frame.width, frame.height)
        if bad:
            return failure(self.name, Status.BAD_PROMPT, bad)
        png = await asyncio.to_thread(_png, frame.color)
        body: dict[str, Any] = {"image": base64.b64encode(png).decode("ascii")}
        if prompt.points:
            body["points"] = [[u, v] for u, v in prompt.points]
            body["labels"] = [1] * len(prompt.points)
        if prompt.box is not None:
            body["box"] = list(prompt.box)
        if prompt.text:
            body["text"] = prompt.text
        if self.text_threshold is not None:
            body["params"] = {"text_threshold": self.text_threshold}
        headers = {"Authorization": f"Bearer {self.api_key}"} if self.api_key else {}
        t1 = time.perf_counter()
        reply = None
        async with httpx.AsyncClient(timeout=self.timeout_s) as client:
            for attempt in range(self.retries + 1):
                try:
                    reply = await client.post(f"{self.url}/segment", json=body, headers=headers)
                except httpx.TimeoutException:
                    return failure(self.name, Status.SEGMENTER_ERROR, f"the SAM server at {self.url} did not answer "
                                   f"within {self.timeout_s:g} s (AERMANI_SAM_TIMEOUT_S)")
                except httpx.HTTPError as e:
                    if attempt < self.retries:
                        await asyncio.sleep(0.2 * 2 ** attempt)
                        continue
                    return failure(self.name, Status.SEGMENTER_ERROR, f"cannot reach the SAM server at {self.url}: "
                                   f"{type(e).__name__}: {e}; is scripts/serve_sam.py running there?")
                if reply.status_code in (502, 503, 504) and attempt < self.retries:
                    await asyncio.sleep(0.2 * 2 ** attempt)
                    continue
                break
        t2 = time.perf_counter()
        err = _error_text(reply)
        if reply.status_code == 401:
            return failure(self.name, Status.SEGMENTER_ERROR, f"the SAM server refused the token ({err}); set "
                           "AERMANI_SAM_API_KEY to the server's key")
        if 400 <= reply.status_code < 500:
            return failure(self.name, Status.BAD_PROMPT, f"the SAM server rejected the request: {err}")
        if reply.status_code != 200:
            return failure(self.name, Status.SEGMENTER_ERROR, f"the SAM server failed (HTTP {reply.status_code}): {err}")
        try:
            doc = reply.json()
            status = _STATUSES[doc["status"]]
        except (ValueError, KeyError, TypeError):
            return failure(self.name, Status.SEGMENTER_ERROR, "the SAM server's answer is not the expected JSON "
                           "{status, message, mask, score}")
        ev = {k: doc.get(k) for k in ("model", "family", "extra") if doc.get(k) is not None}
        ev["server_ms"] = (doc.get("timings_ms") or {}).get("model")
        if status != Status.OK:
            r = failure(self.name, status, str(doc.get("message") or status.value), **ev)
            r.score = doc.get("score")
            return r
        try:
            mask = _decode_mask(doc.get("mask"))
        except ValueError as e:
            return failure(self.name, Status.SEGMENTER_ERROR, f"the SAM server's mask is unusable: {e}", **ev)
        if mask.shape != (frame.height, frame.width):
            return failure(self.name, Status.SEGMENTER_ERROR, f"the SAM server's mask is {mask.shape[1]}x{mask.shape[0]}, "
                           f"not the image's {frame.width}x{frame.height}", **ev)
        if not mask.any():
            return failure(self.name, Status.NO_OBJECT, "the SAM server returned an empty mask", **ev)
        t3 = time.perf_counter()
        return SegmentationResult(mask=mask, status=Status.OK, backend=self.name,
                                  message=str(doc.get("message") or f"object segmented: {int(mask.sum())} px"),
                                  score=doc.get("score"), evidence=ev,
                                  timings_ms={"encode": (t1 - t0) * 1e3, "request": (t2 - t1) * 1e3,
                                              "decode": (t3 - t2) * 1e3, "total": (t3 - t0) * 1e3})


def _png(rgb: np.ndarray) -> bytes:
    import cv2
    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise ValueError("could not encode the image")
    return buf.tobytes()


def _decode_mask(b64: Any) -> np.ndarray:
    import cv2
    if not isinstance(b64, str) or not b64:
        raise ValueError("missing")
    try:
        raw = base64.b64decode(b64, validate=True)
    except (binascii.Error, ValueError):
        raise ValueError("not base64") from None
    m = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_GRAYSCALE)
    if m is None:
        raise ValueError("not a PNG")
    return m > 127


def _error_text(reply) -> str:
    try:
        doc = reply.json()
        if isinstance(doc, dict) and doc.get("error"):
            return str(doc["error"])[:300]
    except ValueError:
        pass
    return reply.text[:200] or f"HTTP {reply.status_code}"
