"""Replicate predictions: Prefer: wait, starting/processing polling, failures, cancel on timeout."""
from __future__ import annotations

import base64

import numpy as np
import pytest

from pipeline.localize import get_localizer
from pipeline.prompt import edit_prompt

from .conftest import FAST, KEY, assert_near, assert_no_key
from .emulators import decode_png

INSTR = "put the banana in the bowl"


def loc(emu, **kw):
    return get_localizer("replicate", base_url=emu.url, **{**FAST, **kw})


@pytest.mark.parametrize("name,model,field", [
    ("replicate-flux-kontext", "black-forest-labs/flux-kontext-pro", "input_image"),
    ("replicate-qwen-image-edit", "qwen/qwen-image-edit-plus", "image"),
])
async def test_polling_flow(replicate_emu, scene, name, model, field):
    replicate_emu.pending_polls = 3
    replicate_emu.dot = (333.0, 111.0)
    r = await get_localizer(name, base_url=replicate_emu.url, **FAST).localize(scene, INSTR)
    assert_near(r, replicate_emu.dot)
    assert r.evidence["provider_meta"]["states"] == ["starting", "processing", "succeeded"]
    create = replicate_emu.requests[0]
    assert create.path == f"/v1/models/{model}/predictions"
    assert create.headers["authorization"] == f"Bearer {KEY}"
    assert create.headers["prefer"].startswith("wait=")
    inp = create.json["input"]
    ref = inp[field] if field == "input_image" else inp[field][0]
    assert np.array_equal(decode_png(base64.b64decode(ref.partition(",")[2])), scene)
    assert inp["prompt"] == edit_prompt(INSTR)
    assert inp["output_format"] == "png" and inp["aspect_ratio"] == "match_input_image"
    assert "authorization" not in replicate_emu.matching("^/files/")[0].headers
    assert_no_key(r)


async def test_finished_within_prefer_wait(replicate_emu, scene):
    replicate_emu.finish_within_wait = True
    r = await loc(replicate_emu).localize(scene, INSTR)
    assert_near(r, replicate_emu.dot)
    assert len(replicate_emu.matching("^/v1/")) == 1


async def test_failed_prediction_nsfw_is_blocked(replicate_emu, scene):
    replicate_emu.fail_with = "Prediction failed: the input or output was flagged as sensitive (E005)"
    r = await loc(replicate_emu).localize(scene, INSTR)
    assert r.status == "editor_blocked" and "E005" in r.message


async def test_failed_prediction_other(replicate_emu, scene):
    replicate_emu.fail_with = "CUDA out of memory"
    r = await loc(replicate_emu).localize(scene, INSTR)
    assert r.status == "editor_error" and "CUDA out of memory" in r.message


async def test_timeout_cancels(replicate_emu, scene):
    replicate_emu.pending_polls = 10 ** 6
    r = await loc(replicate_emu, timeout_s=1.5).localize(scene, INSTR)   # long enough to create the prediction on a loaded host
    assert r.status == "editor_timeout"
    cancels = replicate_emu.matching("/cancel$")
    assert cancels and cancels[0].method == "POST"


async def test_throttled_429_then_ok(replicate_emu, scene):
    replicate_emu.fail_next(429, {"detail": "Request was throttled. Expected available in 1 second.", "status": 429},
                            headers={"Retry-After": "0.1"}, path_re="predictions$")
    r = await loc(replicate_emu).localize(scene, INSTR)
    assert r.ok
