"""Robust provider calls: deadline, bounded retries with backoff (Retry-After honoured), response
size caps, status mapping, per-backend concurrency limits and API-key redaction.

Everything a provider can do wrong ends as a ProviderError carrying a Status from the shared
vocabulary and a message that is safe to show (keys redacted) and says what to do next.
"""
from __future__ import annotations

import asyncio
import email.utils
import json
import logging
import random
import re
import threading
import time
import weakref
from dataclasses import dataclass, field
from typing import Any
from urllib.parse import urlsplit

import httpx

from ..errors import StageFailure, Status

log = logging.getLogger("aermani.localize")

RETRYABLE_HTTP = frozenset({408, 425, 429, 500, 502, 503, 504, 520, 522, 524, 529})
_MSG_MAX = 400
_BLOCK_WORDS = ("moderation_blocked", "safety", "content_policy", "content policy", "nsfw", "sensitive", "prohibited",
                "e005")


class ProviderError(StageFailure):
    """A provider call failed; `status` is one of the editor_* statuses (or no_marker/ambiguous)."""

    def __init__(self, status: Status, message: str, *, http_status: int | None = None,
                 retry_after_s: float | None = None, retryable: bool = False):
        super().__init__(status, message)
        self.http_status = http_status
        self.retry_after_s = retry_after_s
        self.retryable = retryable


# ----------------------------------------------------------------------------- redaction
_GENERIC_SECRET = re.compile(r"(?i)(key=|token=|bearer\s+|key\s+|x-goog-api-key:\s*|authorization:\s*)([A-Za-z0-9_\-:.]{12,})")


class Redactor:
    """Replaces the configured secrets (and anything that looks like a key after key=/Bearer) with ***."""

    def __init__(self, *secrets: str | None):
        self.secrets = sorted({s for s in secrets if s and len(s) >= 4}, key=len, reverse=True)

    def __call__(self, text: Any) -> str:
        s = str(text)
        for secret in self.secrets:
            s = s.replace(secret, "***")
        return _GENERIC_SECRET.sub(lambda m: m.group(1) + "***", s)


def truncate(text: str, n: int = _MSG_MAX) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= n else text[: n - 3] + "..."


# ----------------------------------------------------------------------------- concurrency
_LIMITERS: "weakref.WeakKeyDictionary[asyncio.AbstractEventLoop, dict[str, asyncio.Semaphore]]" = weakref.WeakKeyDictionary()


def limiter(key: str, limit: int) -> asyncio.Semaphore:
    """The semaphore bounding in-flight calls for `key` (backend + base URL) on the running loop.

    asyncio primitives belong to one loop, so there is one table per loop (tests run many loops)."""
    loop = asyncio.get_running_loop()
    table = _LIMITERS.setdefault(loop, {})
    sem = table.get(key)
    if sem is None or getattr(sem, "_aermani_limit", None) != limit:
        sem = asyncio.Semaphore(limit)
        sem._aermani_limit = limit  # type: ignore[attr-defined]
        table[key] = sem
    return sem


# ----------------------------------------------------------------------------- errors
def parse_retry_after(value: str | None, now: float | None = None) -> float | None:
    """Retry-After as seconds (delta-seconds or an HTTP date), None if absent or unreadable."""
    if not value:
        return None
    value = value.strip()
    try:
        return max(0.0, float(value))
    except ValueError:
        pass
    try:
        dt = email.utils.parsedate_to_datetime(value)
    except (TypeError, ValueError):
        return None
    if dt is None:
        return None
    return max(0.0, dt.timestamp() - (now if now is not None else time.time()))


def _find_retry_delay(obj: Any) -> float | None:
    """Google's RetryInfo detail: {"@type": ".../google.rpc.RetryInfo", "retryDelay": "37s"}."""
    if isinstance(obj, dict):
        rd = obj.get("retryDelay")
        if isinstance(rd, str) and rd.endswith("s"):
            try:
                return float(rd[:-1])
            except ValueError:
                pass
        for v in obj.values():
            r = _find_retry_delay(v)
            if r is not None:
                return r
    elif isinstance(obj, list):
        for v in obj:
            r = _find_retry_delay(v)
            if r is not None:
                return r
    return None


def provider_message(body: bytes, content_type: str = "") -> str:
    """The human part of an error body: JSON error.message/detail/..., an HTML page's title, or text."""
    text = body[:20000].decode("utf-8", "replace").strip()
    if not text:
        return "(empty body)"
    try:
        data = json.loads(text)
    except ValueError:
        data = None
    if data is not None:
        return truncate(_json_error_text(data))
    if "html" in content_type.lower() or text.lstrip()[:15].lower().startswith(("<!doctype", "<html")):
        m = re.search(r"<title[^>]*>(.*?)</title>", text, re.I | re.S)
        return truncate("an HTML page" + (f" titled {m.group(1).strip()!r}" if m else "") + " instead of the API's JSON")
    return truncate(text)


def _json_error_text(data: Any) -> str:
    if isinstance(data, dict):
        err = data.get("error")
        if isinstance(err, dict):
            parts = [str(err[k]) for k in ("status", "code", "type") if err.get(k)]
            msg = err.get("message") or err.get("detail") or ""
            return (" ".join(dict.fromkeys(parts)) + ": " if parts else "") + str(msg)
        if isinstance(err, str) and err:
            return err
        detail = data.get("detail")
        if isinstance(detail, list):  # FastAPI/fal 422: [{"loc": [...], "msg": "...", "type": "..."}]
            return "; ".join(f"{'.'.join(str(p) for p in d.get('loc', []))}: {d.get('msg', d)}" if isinstance(d, dict) else str(d)
                             for d in detail[:5])
        if detail:
            return str(detail)
        for k in ("message", "title", "msg"):
            if data.get(k):
                return str(data[k])
    if isinstance(data, list) and data:
        return _json_error_text(data[0])
    return json.dumps(data)[:_MSG_MAX]


def status_for_http(code: int, message: str) -> Status:
    low = message.lower()
    if code in (401, 403) or "api_key_invalid" in low or "api key not valid" in low:
        return Status.EDITOR_AUTH
    if code in (402, 429) or "resource_exhausted" in low or "insufficient_quota" in low:
        return Status.EDITOR_QUOTA
    if code in (400, 422, 451) and any(w in low for w in _BLOCK_WORDS):
        return Status.EDITOR_BLOCKED
    if code in (408, 504):
        return Status.EDITOR_TIMEOUT
    return Status.EDITOR_ERROR


_HINTS = {
    Status.EDITOR_AUTH: "check the API key ({env})",
    Status.EDITOR_QUOTA: "quota or rate limit reached; wait, lower max_concurrency, or check billing",
    Status.EDITOR_BLOCKED: "the provider's safety system refused the request; rephrase or use another backend",
}


# ----------------------------------------------------------------------------- the client
@dataclass
class Reply:
    status_code: int
    headers: httpx.Headers
    content: bytes
    url: str

    async def json_async(self, what: str = "response") -> Any:
        """json() off the event loop for big bodies (inline base64 images run to tens of MB)."""
        if len(self.content) > (256 << 10):
            return await asyncio.to_thread(self.json, what)
        return self.json(what)

    def json(self, what: str = "response") -> Any:
        try:
            return json.loads(self.content)
        except ValueError:
            raise ProviderError(Status.EDITOR_MALFORMED,
                                f"{what} is not JSON: {provider_message(self.content, self.headers.get('content-type', ''))}",
                                http_status=self.status_code) from None


_SSL: list = []
_SSL_LOCK = threading.Lock()


def _ssl_context():
    """One TLS context for every call: building one loads the CA bundle (~30 ms of CPU), which a
    client per call did on the event loop - twenty concurrent jobs stalled a server for 0.5 s."""
    if not _SSL:
        with _SSL_LOCK:
            if not _SSL:
                _SSL.append(httpx.create_ssl_context())
    return _SSL[0]


@dataclass
class ProviderClient:
    """One localize() call's HTTP session: shares a deadline, a retry budget and a redactor.

    Used as `async with ProviderClient(...) as pc: reply = await pc.request(...)`."""

    backend: str
    deadline: float                      # time.monotonic() by which everything must be done
    timeout_s: float
    redact: Redactor
    key_env: str = ""
    max_retries: int = 3
    backoff_base_s: float = 1.0
    backoff_max_s: float = 30.0
    max_retry_after_s: float = 90.0
    max_response_bytes: int = 64 << 20
    transport: httpx.AsyncBaseTransport | None = None
    last_error: str = ""
    progress: str = ""                   # what the job was doing (queue state), for timeout messages
    attempts: int = 0
    retries_log: list[dict[str, Any]] = field(default_factory=list)
    _client: httpx.AsyncClient | None = None

    async def __aenter__(self) -> "ProviderClient":
        self._client = httpx.AsyncClient(transport=self.transport, follow_redirects=True, verify=_ssl_context(),
                                         limits=httpx.Limits(max_connections=64, max_keepalive_connections=16),
                                         headers={"User-Agent": "aermani-place/0.1"})
        return self

    async def __aexit__(self, *exc) -> None:
        if self._client is not None:
            await self._client.aclose()

    def remaining_s(self) -> float:
        return self.deadline - time.monotonic()

    def timeout_error(self, doing: str) -> ProviderError:
        last = f"; last problem: {self.last_error}" if self.last_error else ""
        state = f" ({self.progress}{last})" if self.progress else (f" ({last[2:]})" if last else "")
        return ProviderError(Status.EDITOR_TIMEOUT, f"{self.backend}: timed out after {self.timeout_s:g} s while {doing}{state}; "
                             "raise timeout_s or retry later")

    async def request(self, method: str, url: str, *, retry: bool = True, ok_codes: tuple[int, ...] = (),
                      what: str = "request", **kwargs: Any) -> Reply:
        """Send with retries on 408/429/5xx/connection errors; raise ProviderError on final failure.

        2xx (and `ok_codes`) return a Reply. Sleeps honour Retry-After / Google RetryInfo but never
        outlive the deadline: then the call fails at once with the last error's status."""
        assert self._client is not None, "use ProviderClient as an async context manager"
        host = urlsplit(url).netloc or url[:40]
        attempt = 0
        while True:
            attempt += 1
            self.attempts += 1
            left = self.remaining_s()
            if left <= 0:
                raise self.timeout_error(what)
            err: ProviderError
            try:
                reply = await self._send(method, url, min(left, 600.0), **kwargs)
            except httpx.TimeoutException:
                err = ProviderError(Status.EDITOR_TIMEOUT, f"{self.backend}: {what} to {host} timed out", retryable=True)
            except httpx.TransportError as e:
                err = ProviderError(Status.EDITOR_ERROR, f"{self.backend}: cannot reach {host} ({type(e).__name__}: "
                                    f"{truncate(self.redact(e), 160)})", retryable=True)
            else:
                if 200 <= reply.status_code < 300 or reply.status_code in ok_codes:
                    return reply
                err = self._http_error(reply, what, host)
            self.last_error = err.message
            if err.status == Status.EDITOR_TIMEOUT and self.remaining_s() <= 0.05:
                raise self.timeout_error(what)      # our deadline, not the provider's
            if not (retry and err.retryable and attempt <= self.max_retries):
                raise err
            delay = min(self.backoff_max_s, self.backoff_base_s * (2 ** (attempt - 1))) * random.uniform(0.5, 1.0)
            if err.retry_after_s is not None:
                if err.retry_after_s > self.max_retry_after_s:
                    raise ProviderError(err.status, err.message + f" (provider asks to retry after {err.retry_after_s:.0f} s)",
                                        http_status=err.http_status)
                delay = err.retry_after_s
            if delay >= self.remaining_s():
                if err.status == Status.EDITOR_TIMEOUT:
                    raise self.timeout_error(what)
                raise ProviderError(err.status, err.message + f" (no time left for another try within timeout_s)",
                                    http_status=err.http_status)
            self.retries_log.append({"attempt": attempt, "error": err.message, "sleep_s": round(delay, 3)})
            log.info("%s: retrying in %.2fs after: %s", self.backend, delay, err.message)
            await asyncio.sleep(delay)

    async def _send(self, method: str, url: str, timeout_s: float, **kwargs: Any) -> Reply:
        assert self._client is not None
        async with self._client.stream(method, url, timeout=httpx.Timeout(timeout_s, connect=min(timeout_s, 15.0)),
                                       **kwargs) as resp:
            declared = resp.headers.get("content-length")
            if declared and declared.isdigit() and int(declared) > self.max_response_bytes:
                raise ProviderError(Status.EDITOR_MALFORMED, f"{self.backend}: response of {int(declared) >> 20} MB exceeds "
                                    f"the {self.max_response_bytes >> 20} MB cap (max_response_mb)")
            chunks, total = [], 0
            async for chunk in resp.aiter_bytes():
                total += len(chunk)
                if total > self.max_response_bytes:
                    raise ProviderError(Status.EDITOR_MALFORMED, f"{self.backend}: response exceeds the "
                                        f"{self.max_response_bytes >> 20} MB cap (max_response_mb)")
                chunks.append(chunk)
            return Reply(resp.status_code, resp.headers, b"".join(chunks), str(resp.url))

    def _http_error(self, reply: Reply, what: str, host: str) -> ProviderError:
        code = reply.status_code
        msg = self.redact(provider_message(reply.content, reply.headers.get("content-type", "")))
        status = status_for_http(code, msg)
        retry_after = parse_retry_after(reply.headers.get("retry-after"))
        if retry_after is None and code in (429, 503):
            try:
                retry_after = _find_retry_delay(json.loads(reply.content))
            except ValueError:
                pass
        low = msg.lower()
        # An exhausted quota (not a rate limit) does not recover by retrying.
        hard_quota = "insufficient_quota" in low or "limit: 0" in low or code == 402
        retryable = code in RETRYABLE_HTTP and not hard_quota
        text = f"{self.backend}: {what} failed with HTTP {code} from {host}: {msg}"
        hint = _HINTS.get(status)
        if hint:
            text += " - " + hint.format(env=self.key_env or "the backend's key variable")
        if code == 404:
            text += " - check the model id (retired preview models return 404)"
        return ProviderError(status, text, http_status=code, retry_after_s=retry_after, retryable=retryable)
