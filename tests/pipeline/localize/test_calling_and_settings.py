"""Retry/backoff helpers, status mapping, redaction, settings from the environment, concurrency."""
from __future__ import annotations

import asyncio
import email.utils
import json
import time

import pytest

from pipeline.errors import Status
from pipeline.localize import get_localizer
from pipeline.localize.calling import Redactor, parse_retry_after, provider_message, status_for_http
from pipeline.localize.settings import FalSettings, GeminiSettings, OpenAISettings, ReplicateSettings

from .conftest import FAST, KEY
from .emulators import GeminiEmulator


def test_parse_retry_after():
    assert parse_retry_after("7") == 7.0
    assert parse_retry_after("0.5") == 0.5
    now = time.time()
    date = email.utils.formatdate(now + 30, usegmt=True)
    assert 28 <= parse_retry_after(date, now=now) <= 31
    assert parse_retry_after("soon") is None and parse_retry_after(None) is None


def test_status_mapping():
    assert status_for_http(401, "") == Status.EDITOR_AUTH
    assert status_for_http(400, "API key not valid") == Status.EDITOR_AUTH
    assert status_for_http(429, "") == Status.EDITOR_QUOTA
    assert status_for_http(400, "moderation_blocked: rejected by the safety system") == Status.EDITOR_BLOCKED
    assert status_for_http(504, "") == Status.EDITOR_TIMEOUT
    assert status_for_http(500, "") == Status.EDITOR_ERROR


def test_provider_message():
    assert "titled 'Bad Gateway'" in provider_message(b"<html><title>Bad Gateway</title></html>", "text/html")
    assert provider_message(b'{"error": {"message": "boom", "code": 400, "status": "INVALID_ARGUMENT"}}') == \
        "INVALID_ARGUMENT 400: boom"
    assert provider_message(b'{"detail": "Unauthorized"}') == "Unauthorized"
    assert provider_message(b"") == "(empty body)"


def test_redactor():
    r = Redactor("supersecretkey123")
    assert r("bad key supersecretkey123 used") == "bad key *** used"
    assert "abcdefghijklmnop" not in r("url?key=abcdefghijklmnop&x=1")
    assert "sk-abcdefghijklmnop" not in r("Authorization: Bearer sk-abcdefghijklmnop")


def test_keys_from_provider_env_names(monkeypatch):
    for v in ("AERMANI_GEMINI_API_KEY", "GEMINI_API_KEY", "GOOGLE_API_KEY"):
        monkeypatch.delenv(v, raising=False)
    monkeypatch.setenv("GOOGLE_API_KEY", "g-key-from-google-var")
    assert GeminiSettings().key() == "g-key-from-google-var"
    monkeypatch.setenv("AERMANI_GEMINI_API_KEY", "aermani-wins")
    assert GeminiSettings().key() == "aermani-wins"
    monkeypatch.setenv("FAL_KEY", "fal-k")
    monkeypatch.setenv("REPLICATE_API_TOKEN", "r8_tok")
    monkeypatch.setenv("OPENAI_API_KEY", "sk-o")
    assert FalSettings().key() == "fal-k" and ReplicateSettings().key() == "r8_tok" and OpenAISettings().key() == "sk-o"
    monkeypatch.setenv("AERMANI_GEMINI_TIMEOUT_S", "12.5")
    monkeypatch.setenv("AERMANI_GEMINI_BASE_URL", "http://127.0.0.1:9/")
    s = GeminiSettings()
    assert s.timeout_s == 12.5 and s.base_url == "http://127.0.0.1:9"


def test_keys_never_in_repr_or_dump(monkeypatch):
    s = GeminiSettings(api_key="very-secret-value-42")
    assert "very-secret-value-42" not in repr(s)
    assert "very-secret-value-42" not in s.model_dump_json()
    assert "very-secret-value-42" not in json.dumps(s.model_dump(mode="json"))


def test_bad_setting_is_an_actionable_input_error():
    from pipeline.errors import InputError
    with pytest.raises(InputError, match="timeout_s"):
        get_localizer("gemini", timeout_s=-1)


async def test_ten_concurrent_calls_are_all_in_flight_at_once(scene):
    """No backend blocks the event loop: with a provider that holds every request for 2 s, all 10
    concurrent calls reach it before the first is answered (a blocking client would send them one
    after another, 2 s apart). The wall-time figures are scripts/bench_concurrency.py's job."""
    delay_s = 2.0
    with GeminiEmulator(api_key=KEY, delay_s=delay_s) as emu:
        loc = get_localizer("gemini", base_url=emu.url, **{**FAST, "max_concurrency": 16})
        rs = await asyncio.gather(*(loc.localize(scene, "x") for _ in range(10)))
        arrivals = sorted(r.t for r in emu.requests)
    assert all(r.ok for r in rs), [r.message for r in rs if not r.ok]
    assert len(arrivals) == 10
    assert arrivals[-1] - arrivals[0] < delay_s, arrivals


async def test_concurrency_limit_is_enforced(scene):
    with GeminiEmulator(api_key=KEY, delay_s=0.3) as emu:
        loc = get_localizer("gemini", base_url=emu.url, **{**FAST, "max_concurrency": 2})
        t0 = time.perf_counter()
        rs = await asyncio.gather(*(loc.localize(scene, "x") for _ in range(4)))
        dt = time.perf_counter() - t0
        starts = sorted(r.t for r in emu.requests)
    assert all(r.ok for r in rs)
    assert dt >= 0.55                      # two waves of 0.3 s
    assert starts[2] - starts[0] >= 0.25   # the third request waited for a slot
    assert max(r.timings_ms["queue_wait"] for r in rs) >= 250
