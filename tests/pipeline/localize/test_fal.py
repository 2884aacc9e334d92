"""fal queue API: submit -> IN_QUEUE/IN_PROGRESS -> COMPLETED -> result -> image; cancel on timeout."""
from __future__ import annotations

import base64

import numpy as np
import pytest

from pipeline.localize import get_localizer
from pipeline.prompt import edit_prompt

from .conftest import FAST, KEY, assert_near, assert_no_key
from .emulators import decode_png

INSTR = "place the can next to the keyboard"


def loc(emu, **kw):
    return get_localizer("fal", base_url=emu.url, **{**FAST, **kw})


@pytest.mark.parametrize("name,model,field,out", [
    ("qwen-image-edit", "fal-ai/qwen-image-edit", "image_url", [1184, 896]),
    ("qwen-image-edit-plus", "fal-ai/qwen-image-edit-plus", "image_urls", [1184, 896]),
    ("flux-kontext", "fal-ai/flux-pro/kontext", "image_url", [1184, 880]),
    ("kling", "fal-ai/kling-image/o1", "image_urls", [1280, 960]),
])
async def test_queue_flow_per_model(fal_emu, scene, name, model, field, out):
    fal_emu.queue_polls, fal_emu.progress_polls = 2, 2
    fal_emu.dot = (97.0, 402.0)
    r = await get_localizer(name, base_url=fal_emu.url, **FAST).localize(scene, INSTR)
    assert_near(r, fal_emu.dot)
    assert r.model_id == model
    meta = r.evidence["provider_meta"]
    assert meta["states"] == ["IN_QUEUE", "IN_PROGRESS", "COMPLETED"]
    assert meta["output_size"] == out
    submit = fal_emu.requests[0]
    assert submit.method == "POST" and submit.path == "/" + model
    assert submit.headers["authorization"] == f"Key {KEY}"
    body = submit.json
    ref = body[field] if field == "image_url" else body[field][0]
    assert ref.startswith("data:image/png;base64,")
    assert np.array_equal(decode_png(base64.b64decode(ref.partition(",")[2])), scene)
    assert edit_prompt(INSTR) in body["prompt"]
    if name == "kling":
        assert "@Image1" in body["prompt"]
    # status/result URLs drop the model's subpath (kontext: fal-ai/flux-pro/requests/...)
    owner_app = "/".join(model.split("/")[:2])
    assert all(q.path.startswith(f"/{owner_app}/requests/") for q in fal_emu.requests[1:-1])
    # the image download never carries the key
    dl = fal_emu.matching(r"^/files/")
    assert len(dl) == 1 and "authorization" not in dl[0].headers
    assert_no_key(r)


async def test_cdn_upload_transport(fal_emu, scene):
    r = await loc(fal_emu, image_transport="cdn", cdn_initiate_url=f"{fal_emu.url}/storage/upload/initiate").localize(scene, INSTR)
    assert_near(r, fal_emu.dot)
    init = fal_emu.matching("/storage/upload/initiate")[0]
    assert init.json == {"content_type": "image/png", "file_name": "scene.png"}
    put = fal_emu.matching("^/cdn-put/")[0]
    assert "authorization" not in put.headers
    assert fal_emu.matching("^/fal-ai/qwen-image-edit$")[0].json["image_url"].startswith(fal_emu.url + "/cdn/")


async def test_timeout_cancels_the_request(fal_emu, scene):
    fal_emu.never_finish = True
    # 2 s, not 0.5: on a loaded CI host the submit and the first status poll took over 0.5 s, so the
    # deadline came before any queue state was seen and the message (rightly) named none
    r = await loc(fal_emu, timeout_s=2.0).localize(scene, INSTR)
    assert r.status == "editor_timeout"
    assert "IN_QUEUE" in r.message
    assert fal_emu.matching(r"/cancel$") and fal_emu.matching(r"/cancel$")[0].method == "PUT"
    assert next(iter(fal_emu.jobs.values()))["cancelled"]


async def test_nsfw_flag_is_blocked(fal_emu, scene):
    fal_emu.nsfw = True
    r = await loc(fal_emu).localize(scene, INSTR)
    assert r.status == "editor_blocked"


async def test_unauthorized(fal_emu, scene):
    r = await loc(fal_emu, api_key="wrong-fal-key-1234567890").localize(scene, INSTR)
    assert r.status == "editor_auth" and "FAL_KEY" in r.message
    assert_no_key(r, "wrong-fal-key-1234567890")


async def test_422_validation_error_message(fal_emu, scene):
    fal_emu.fail_next(422, {"detail": [{"loc": ["body", "image_size"], "msg": "unexpected value", "type": "value_error"}]})
    r = await loc(fal_emu).localize(scene, INSTR)
    assert r.status == "editor_error" and "body.image_size: unexpected value" in r.message


async def test_submit_503_retried(fal_emu, scene):
    fal_emu.fail_next(503, {"detail": "service unavailable"}, headers={"Retry-After": "0.05"}, path_re="^/fal-ai")
    r = await loc(fal_emu).localize(scene, INSTR)
    assert r.ok


async def test_unknown_queue_status(fal_emu, scene):
    fal_emu.fail_next(200, {"status": "EXPLODED"}, path_re="/status$")
    r = await loc(fal_emu).localize(scene, INSTR)
    assert r.status == "editor_error" and "EXPLODED" in r.message
