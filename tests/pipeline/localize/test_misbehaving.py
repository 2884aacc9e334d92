"""A misbehaving provider (garbage JSON, HTML error page, empty image, truncated base64, gigantic
image, oversized body, dropped connection) yields a clear status + message, never an exception."""
from __future__ import annotations

import base64
import logging

import pytest

from pipeline.localize import get_localizer

from .conftest import FAST, KEY, assert_no_key
from .emulators import bomb_png, png_bytes, synthetic_scene

INSTR = "place it on the table"
OK_PNG = png_bytes(synthetic_scene(640, 480, seed=9))
TRUNC_B64 = base64.b64encode(OK_PNG).decode()[: len(base64.b64encode(OK_PNG)) // 2]
BOMB_B64 = base64.b64encode(bomb_png()).decode()                 # 900 MP: PIL itself refuses
BIG_B64 = base64.b64encode(bomb_png(10000, 10000)).decode()     # 100 MP: our cap refuses


def gemini_image(b64: str) -> dict:
    return {"candidates": [{"content": {"parts": [{"inlineData": {"mimeType": "image/png", "data": b64}}]},
                            "finishReason": "STOP"}]}


CASES = [  # (name, status, body, headers, expected status, words in the message)
    ("garbage_json", 200, b"{not json at all", {"Content-Type": "application/json"}, "editor_malformed", "not JSON"),
    ("html_error_page", 502, b"<!DOCTYPE html><html><head><title>502 Bad Gateway</title></head></html>",
     {"Content-Type": "text/html"}, "editor_error", "HTML page"),
    ("html_200", 200, b"<html><title>Login</title></html>", {"Content-Type": "text/html"}, "editor_malformed", "HTML page"),
    ("empty_body", 200, b"", {}, "editor_malformed", "not JSON"),
    ("empty_image", 200, gemini_image(""), {}, "editor_malformed", "empty"),
    ("truncated_base64", 200, gemini_image(TRUNC_B64), {}, "editor_malformed", "truncated"),
    ("not_base64", 200, gemini_image("%%%%not-base64%%%%"), {}, "editor_malformed", "base64"),
    ("not_an_image", 200, gemini_image(base64.b64encode(b"hello world, no pixels here").decode()), {},
     "editor_malformed", "not a readable image"),
    ("gigantic_image", 200, gemini_image(BOMB_B64), {}, "editor_malformed", "MP cap"),
    ("huge_image", 200, gemini_image(BIG_B64), {}, "editor_malformed", "MP cap"),
    ("tiny_image", 200, gemini_image(base64.b64encode(png_bytes(synthetic_scene(200, 150)[:8, :8])).decode()), {},
     "editor_malformed", "only 8x8"),
    ("wrong_shape_json", 200, [1, 2, 3], {}, "editor_malformed", "not a JSON object"),
    ("no_candidates", 200, {"candidates": []}, {}, "editor_malformed", "no candidates"),
]


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
async def test_gemini_misbehaviour(gemini_emu, scene, case, caplog):
    name, code, body, headers, status, words = case
    gemini_emu.fail_next(code, body, headers, times=10)
    with caplog.at_level(logging.DEBUG, logger="aermani"):
        r = await get_localizer("gemini", base_url=gemini_emu.url, **{**FAST, "max_retries": 1}).localize(scene, INSTR)
    assert r.status == status, r.message
    assert words.lower() in r.message.lower(), r.message
    assert r.pixel is None
    assert_no_key(r)
    assert KEY not in caplog.text


async def test_oversized_response_body_is_capped(gemini_emu, scene):
    gemini_emu.fail_next(200, b"x" * (3 << 20), {"Content-Type": "application/json"})
    r = await get_localizer("gemini", base_url=gemini_emu.url, max_response_mb=1, **FAST).localize(scene, INSTR)
    assert r.status == "editor_malformed" and "cap" in r.message


async def test_connection_refused_is_editor_error(scene):
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    r = await get_localizer("gemini", base_url=f"http://127.0.0.1:{port}", **{**FAST, "max_retries": 1}).localize(scene, INSTR)
    assert r.status == "editor_error" and "cannot reach" in r.message


async def test_slow_provider_times_out(gemini_emu, scene):
    gemini_emu.fail_next(200, gemini_image(""), delay_s=2.0)
    r = await get_localizer("gemini", base_url=gemini_emu.url, **{**FAST, "timeout_s": 0.4}).localize(scene, INSTR)
    assert r.status == "editor_timeout" and "timeout_s" in r.message


@pytest.mark.parametrize("backend,emu_fixture,path_re", [
    ("openai", "openai_emu", "edits"), ("fal", "fal_emu", "requests/[^/]+$"), ("replicate", "replicate_emu", "^/files/"),
])
@pytest.mark.parametrize("body,headers,status", [
    (b"{broken", {"Content-Type": "application/json"}, "editor_malformed"),
    (b"<html><title>oops</title></html>", {"Content-Type": "text/html"}, "editor_malformed"),
])
async def test_other_backends_misbehaviour(request, scene, backend, emu_fixture, path_re, body, headers, status):
    emu = request.getfixturevalue(emu_fixture)
    emu.fail_next(200, body, headers, times=10, path_re=path_re)
    r = await get_localizer(backend, base_url=emu.url, **FAST).localize(scene, INSTR)
    assert r.status == status, r.message
    assert_no_key(r)


async def test_bad_caller_input_raises_input_error(gemini_emu):
    from pipeline.errors import InputError
    loc = get_localizer("gemini", base_url=gemini_emu.url, **FAST)
    with pytest.raises(InputError):
        await loc.localize("not an image", INSTR)
    with pytest.raises(InputError):
        await loc.localize(synthetic_scene(), "   ")
    assert gemini_emu.requests == []


async def test_loop_stays_usable_after_many_failures(gemini_emu, scene):
    gemini_emu.fail_next(200, b"garbage", times=5)
    loc = get_localizer("gemini", base_url=gemini_emu.url, **{**FAST, "max_retries": 0})
    for _ in range(5):
        assert (await loc.localize(scene, INSTR)).status == "editor_malformed"
    assert (await loc.localize(scene, INSTR)).ok
