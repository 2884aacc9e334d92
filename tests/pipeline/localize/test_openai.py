"""OpenAI Images edits: multipart request, fixed sizes (pad/crop then map back), moderation blocks."""
from __future__ import annotations

import numpy as np
import pytest

from pipeline.localize import get_localizer
from pipeline.localize.editors.openai import pick_size
from pipeline.prompt import edit_prompt

from .conftest import FAST, KEY, assert_near, assert_no_key
from .emulators import decode_png

INSTR = "put the mug on the coaster"


def loc(emu, **kw):
    return get_localizer("openai", base_url=emu.url, **{**FAST, **kw})


def test_pick_size():
    assert pick_size(640, 480) == (1536, 1024)
    assert pick_size(480, 640) == (1024, 1536)
    assert pick_size(500, 500) == (1024, 1024)


async def test_padded_request_and_pixel_mapped_back(openai_emu, scene):
    goal = (512.0, 123.0)
    # 640x480 padded to 3:2 -> canvas 720x480 (pad_x 40), sent at 1536x1024. Derived by hand:
    openai_emu.dot_fn = lambda rw, rh: ((goal[0] + 40) * rw / 720, goal[1] * rh / 480)
    r = await loc(openai_emu).localize(scene, INSTR)
    assert_near(r, goal)
    (req,) = openai_emu.requests
    assert req.headers["authorization"] == f"Bearer {KEY}"
    assert req.headers["content-type"].startswith("multipart/form-data")
    form = req.form()
    assert form["model"] == "gpt-image-1" and form["size"] == "1536x1024" and form["prompt"] == edit_prompt(INSTR)
    assert form["output_format"] == "png" and form["input_fidelity"] == "high"
    fn, data, ctype = form["image"]
    assert ctype == "image/png"
    sent = decode_png(data)
    assert sent.shape == (1024, 1536, 3)
    # the padding is neutral grey, the scene sits in the middle
    assert np.all(sent[:, :40] == 127)
    # evidence: the edit in the input's framing (padding removed), at the provider's scale
    assert r.evidence["edited_image"].shape[1] / r.evidence["edited_image"].shape[0] == pytest.approx(640 / 480, rel=0.01)
    assert r.evidence["provider_meta"]["framing"]["pad_x"] == 40
    assert_no_key(r)


async def test_crop_mode(openai_emu, scene):
    goal = (320.0, 240.0)
    # crop 640x480 to 3:2 -> 640x427 (crop top 26), sent 1536x1024
    openai_emu.dot_fn = lambda rw, rh: (goal[0] * rw / 640, (goal[1] - 26) * rh / 427)
    r = await loc(openai_emu, fit="crop").localize(scene, INSTR)
    assert_near(r, goal)


async def test_mini_model_drops_input_fidelity(openai_emu, scene):
    await get_localizer("gpt-image", base_url=openai_emu.url, model="gpt-image-1-mini", **FAST).localize(scene, INSTR)
    assert "input_fidelity" not in openai_emu.requests[0].form()


async def test_moderation_blocked_400(openai_emu, scene):
    openai_emu.fail_next(400, {"error": {"message": "Your request was rejected by the safety system. safety_violations=[violence]",
                                         "type": "image_generation_user_error", "param": None, "code": "moderation_blocked"}})
    r = await loc(openai_emu).localize(scene, INSTR)
    assert r.status == "editor_blocked" and "safety system" in r.message
    assert len(openai_emu.requests) == 1           # not retried


async def test_insufficient_quota_is_not_retried(openai_emu, scene):
    openai_emu.fail_next(429, {"error": {"message": "You exceeded your current quota", "type": "insufficient_quota",
                                         "code": "insufficient_quota"}}, times=10)
    r = await loc(openai_emu).localize(scene, INSTR)
    assert r.status == "editor_quota" and len(openai_emu.requests) == 1


async def test_rate_limit_429_retried(openai_emu, scene):
    openai_emu.fail_next(429, {"error": {"message": "Rate limit reached", "type": "requests", "code": "rate_limit_exceeded"}},
                         headers={"Retry-After": "0.1"})
    r = await loc(openai_emu).localize(scene, INSTR)
    assert r.ok and len(openai_emu.requests) == 2


async def test_bad_key(openai_emu, scene):
    r = await loc(openai_emu, api_key="sk-wrong-secret-000000000000").localize(scene, INSTR)
    assert r.status == "editor_auth" and "OPENAI_API_KEY" in r.message
    assert_no_key(r, "sk-wrong-secret-000000000000")


async def test_missing_b64(openai_emu, scene):
    openai_emu.fail_next(200, {"created": 1, "data": [{}]})
    r = await loc(openai_emu).localize(scene, INSTR)
    assert r.status == "editor_malformed"
