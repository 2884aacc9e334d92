"""Gemini image edit against the wire-format emulator: request shape, thought parts, safety
blocks, retries, output at a different size than the input."""
from __future__ import annotations

import base64
import time

import numpy as np
import pytest

from pipeline.localize import get_localizer
from pipeline.prompt import edit_prompt

from .conftest import FAST, KEY, assert_near, assert_no_key
from .emulators import decode_png, synthetic_scene

INSTR = "place the battery in the red bin"


def loc(emu, **kw):
    return get_localizer("gemini", base_url=emu.url, **{**FAST, **kw})


async def test_full_path_lands_on_the_chosen_pixel_and_request_is_well_formed(gemini_emu, scene):
    gemini_emu.dot = (412.0, 287.0)
    r = await loc(gemini_emu).localize(scene, INSTR)
    assert_near(r, gemini_emu.dot)
    assert r.backend == "gemini" and r.model_id == "gemini-3-pro-image-preview"
    # 640x480 -> 4:3 -> 1200x896 from the Pro model: a different scale per axis
    assert r.evidence["provider_meta"]["output_size"] == [1200, 896]
    assert r.evidence["edited_image"].shape == (896, 1200, 3)
    (req,) = gemini_emu.requests
    assert req.path == "/v1beta/models/gemini-3-pro-image-preview:generateContent"
    assert req.headers["x-goog-api-key"] == KEY
    assert "key=" not in req.path
    body = req.json
    parts = body["contents"][0]["parts"]
    assert parts[0]["inline_data"]["mime_type"] == "image/png"
    sent = decode_png(base64.b64decode(parts[0]["inline_data"]["data"]))
    assert np.array_equal(sent, scene)           # lossless, unpadded: 4:3 is a supported ratio
    assert parts[1]["text"] == edit_prompt(INSTR)
    assert "Instruction: place the battery in the red bin" in parts[1]["text"]
    assert body["generationConfig"]["responseModalities"] == ["IMAGE"]
    assert body["generationConfig"]["imageConfig"] == {"aspectRatio": "4:3"}
    assert_no_key(r)


async def test_flash_model_and_thought_parts_are_skipped(gemini_emu, scene):
    gemini_emu.thoughts = 2
    gemini_emu.dot = (150.0, 380.0)
    r = await loc(gemini_emu, model="gemini-2.5-flash-image").localize(scene, INSTR)
    assert_near(r, gemini_emu.dot)
    assert r.evidence["provider_meta"]["thought_parts"] == 2
    assert r.evidence["provider_meta"]["output_size"] == [1184, 864]
    assert gemini_emu.requests[0].path.endswith("/gemini-2.5-flash-image:generateContent")


async def test_alias_nano_banana_pro(gemini_emu, scene):
    r = await get_localizer("nano-banana-pro", base_url=gemini_emu.url, **FAST).localize(scene, INSTR)
    assert_near(r, gemini_emu.dot)
    assert r.model_id == "gemini-3-pro-image-preview"


async def test_image_size_is_sent_uppercase(gemini_emu, scene):
    await loc(gemini_emu, image_size="2k").localize(scene, INSTR)
    assert gemini_emu.requests[0].json["generationConfig"]["imageConfig"]["imageSize"] == "2K"


async def test_unsupported_aspect_is_padded_and_mapped_back(gemini_emu):
    wide = synthetic_scene(1000, 400, seed=5)         # 2.5:1, nearest supported 21:9 (2.333)
    # The emulator puts the dot where the goal is on the *padded* image it receives:
    # canvas 1000 x round(1000/(21/9))=429, pad_y=(429-400)//2=14.
    goal = (700.0, 250.0)
    gemini_emu.dot_fn = lambda rw, rh: (goal[0] * rw / 1000, (goal[1] + 14) * rh / 429)
    r = await loc(gemini_emu).localize(wide, INSTR)
    assert_near(r, goal)
    assert r.evidence["provider_meta"]["framing"]["pad_y"] == 14
    assert gemini_emu.requests[0].json["generationConfig"]["imageConfig"]["aspectRatio"] == "21:9"
    assert r.evidence["edited_image"].shape[1] / r.evidence["edited_image"].shape[0] == pytest.approx(2.5, rel=0.02)


@pytest.mark.parametrize("reason", ["IMAGE_SAFETY", "PROHIBITED_CONTENT", "NO_IMAGE", "IMAGE_OTHER"])
async def test_http200_safety_block_is_editor_blocked(gemini_emu, scene, reason):
    gemini_emu.safety_block = reason
    r = await loc(gemini_emu).localize(scene, INSTR)
    assert r.status == "editor_blocked" and r.pixel is None
    assert reason in r.message


async def test_prompt_block(gemini_emu, scene):
    gemini_emu.prompt_block = "SAFETY"
    r = await loc(gemini_emu).localize(scene, INSTR)
    assert r.status == "editor_blocked" and "blockReason=SAFETY" in r.message


async def test_429_with_retry_after_is_honoured_then_succeeds(gemini_emu, scene):
    gemini_emu.fail_next(429, {"error": {"code": 429, "status": "RESOURCE_EXHAUSTED", "message": "Quota exceeded"}},
                         headers={"Retry-After": "0.3"})
    t0 = time.monotonic()
    r = await loc(gemini_emu).localize(scene, INSTR)
    assert_near(r, gemini_emu.dot)
    assert len(gemini_emu.requests) == 2
    assert gemini_emu.requests[1].t - gemini_emu.requests[0].t >= 0.28   # waited as told
    assert r.evidence["provider_meta"]["attempts"] == 2
    assert time.monotonic() - t0 < 5


async def test_google_retry_info_delay_is_honoured(gemini_emu, scene):
    gemini_emu.fail_next(429, {"error": {"code": 429, "status": "RESOURCE_EXHAUSTED", "message": "retry in 0.2s",
                                         "details": [{"@type": "type.googleapis.com/google.rpc.RetryInfo",
                                                      "retryDelay": "0.2s"}]}})
    r = await loc(gemini_emu).localize(scene, INSTR)
    assert r.ok
    assert gemini_emu.requests[1].t - gemini_emu.requests[0].t >= 0.18


async def test_5xx_then_success(gemini_emu, scene):
    gemini_emu.fail_next(503, {"error": {"code": 503, "message": "The model is overloaded.", "status": "UNAVAILABLE"}})
    gemini_emu.fail_next(500, "<html><title>Internal error</title></html>", {"Content-Type": "text/html"})
    r = await loc(gemini_emu).localize(scene, INSTR)
    assert_near(r, gemini_emu.dot)
    assert len(gemini_emu.requests) == 3
    assert len(r.evidence["provider_meta"]["retries"]) == 2


async def test_persistent_429_is_quota_after_bounded_retries(gemini_emu, scene):
    gemini_emu.fail_next(429, {"error": {"code": 429, "status": "RESOURCE_EXHAUSTED", "message": "Quota exceeded"}},
                         times=100)
    r = await loc(gemini_emu, max_retries=2).localize(scene, INSTR)
    assert r.status == "editor_quota"
    assert len(gemini_emu.requests) == 3


async def test_free_tier_limit_zero_is_not_retried(gemini_emu, scene):
    gemini_emu.fail_next(429, {"error": {"code": 429, "status": "RESOURCE_EXHAUSTED",
                                         "message": "Quota exceeded for metric ..., limit: 0"}}, times=100)
    r = await loc(gemini_emu).localize(scene, INSTR)
    assert r.status == "editor_quota" and len(gemini_emu.requests) == 1


async def test_bad_key_is_editor_auth_and_key_never_leaks(gemini_emu, scene):
    secret = "AIzaSy-THIS-IS-A-SECRET-KEY-123"
    r = await loc(gemini_emu, api_key=secret).localize(scene, INSTR)
    assert r.status == "editor_auth"
    assert "GEMINI_API_KEY" in r.message
    assert_no_key(r, secret)


async def test_missing_key_is_editor_auth_with_the_variable_to_set(gemini_emu, scene, monkeypatch):
    for v in ("AERMANI_GEMINI_API_KEY", "GEMINI_API_KEY", "GOOGLE_API_KEY"):
        monkeypatch.delenv(v, raising=False)
    kw = {k: v for k, v in FAST.items() if k != "api_key"}
    r = await get_localizer("gemini", base_url=gemini_emu.url, **kw).localize(scene, INSTR)
    assert r.status == "editor_auth" and "GEMINI_API_KEY" in r.message
    assert gemini_emu.requests == []


async def test_retired_model_404_says_check_the_model_id(gemini_emu, scene):
    gemini_emu.fail_next(404, {"error": {"code": 404, "message": "models/gemini-x is not found", "status": "NOT_FOUND"}})
    r = await loc(gemini_emu).localize(scene, INSTR)
    assert r.status == "editor_error" and "model id" in r.message


async def test_text_only_answer_is_an_error_with_the_text(gemini_emu, scene):
    gemini_emu.fail_next(200, {"candidates": [{"content": {"parts": [{"text": "I cannot edit this image."}]},
                                               "finishReason": "STOP"}]})
    r = await loc(gemini_emu).localize(scene, INSTR)
    assert r.status == "editor_error" and "I cannot edit this image." in r.message


async def test_no_dot_is_no_marker(gemini_emu, scene):
    gemini_emu.dot = None
    r = await loc(gemini_emu).localize(scene, INSTR)
    assert r.status == "no_marker" and r.pixel is None
    assert "edited_image" in r.evidence
