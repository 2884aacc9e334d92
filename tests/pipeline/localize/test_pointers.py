"""Pointing backends: answer parsing (fences, several points, empty lists) and the wire path."""
from __future__ import annotations

import pytest

from pipeline.localize import get_localizer
from pipeline.localize.pointers.parsing import (AnswerFormatError, parse_gemini_points, parse_molmo_points,
                                                parse_tuple_points, strip_fences)

from .conftest import FAST, FAST_NOKEY, KEY, assert_near, assert_no_key
from .emulators import OpenAIEmulator

INSTR = "place the apple on the plate"


# ----------------------------------------------------------------------------- parsers
def test_gemini_parser_variants():
    assert parse_gemini_points('```json\n[{"point": [376, 508], "label": "banana"}]\n```') == [(0.508, 0.376)]
    assert parse_gemini_points('Sure! [{"point": [100, 200]}, {"point": [110, 210]}] hope it helps') == \
        [(0.2, 0.1), (0.21, 0.11)]
    assert parse_gemini_points("[]") == []
    assert parse_gemini_points("```json\n[]\n```") == []
    assert parse_gemini_points('[{"box_2d": [100, 200, 300, 400], "label": "bin"}]') == [(0.3, 0.2)]
    # truncated JSON still yields the complete point pairs
    assert parse_gemini_points('[{"point": [500, 250], "label": "a"}, {"point": [5') == [(0.25, 0.5)]
    with pytest.raises(AnswerFormatError):
        parse_gemini_points("I don't know")


def test_molmo_parser_variants():
    assert parse_molmo_points('<point x="63.5" y="44.5" alt="bin">bin</point>') == [(0.635, 0.445)]
    pts = parse_molmo_points('<points x1="10" y1="20" x2="30.5" y2="40" alt="spots">spots</points>')
    assert pts == [(0.1, 0.2), (0.305, 0.4)]
    assert parse_molmo_points("There are none.") == []
    with pytest.raises(AnswerFormatError):
        parse_molmo_points('<point alt="x">x</point>')


def test_tuple_parser_variants():
    assert parse_tuple_points("[(0.461, 0.527), (0.498, 0.521)]") == [(0.461, 0.527), (0.498, 0.521)]
    assert parse_tuple_points("```\n[(0.5, 0.5)]\n```") == [(0.5, 0.5)]
    assert parse_tuple_points("[[0.2, 0.3]]") == [(0.2, 0.3)]
    assert parse_tuple_points("[]") == []
    with pytest.raises(AnswerFormatError):
        parse_tuple_points("the bin is on the left")


def test_strip_fences_unterminated():
    assert strip_fences("```json\n[1, 2]") == "[1, 2]"


# ----------------------------------------------------------------------------- wire path
async def test_gemini_er_full_path(gemini_emu, scene):
    gemini_emu.dot = (321.0, 123.0)
    r = await get_localizer("gemini-er", base_url=gemini_emu.url, **FAST).localize(scene, INSTR)
    assert_near(r, (321.0 * 639 / 640, 123.0 * 479 / 480), tol_px=1.0)   # 0-1000 quantisation
    req = gemini_emu.requests[0]
    assert req.path == "/v1beta/models/gemini-robotics-er-1.5-preview:generateContent"
    body = req.json
    assert body["generationConfig"] == {"temperature": 0.5, "thinkingConfig": {"thinkingBudget": 0}}
    text = body["contents"][0]["parts"][1]["text"]
    assert INSTR in text and "[y, x]" in text and "0-1000" in text
    assert "placement spot" in r.evidence["raw_answer"]
    assert_no_key(r)


async def test_gemini_er_empty_is_no_marker(gemini_emu, scene):
    gemini_emu.dot = None
    r = await get_localizer("gemini-er", base_url=gemini_emu.url, **FAST).localize(scene, INSTR)
    assert r.status == "no_marker" and r.pixel is None


async def test_gemini_er_spread_points_are_ambiguous(gemini_emu, scene):
    gemini_emu.er_answer = lambda w, h: '[{"point": [100, 100]}, {"point": [900, 900]}]'
    r = await get_localizer("gemini-er", base_url=gemini_emu.url, **FAST).localize(scene, INSTR)
    assert r.status == "ambiguous_marker" and r.pixel is None and len(r.evidence["clusters"]) == 2


async def test_gemini_er_garbage_is_malformed(gemini_emu, scene):
    gemini_emu.er_answer = lambda w, h: "The best place is probably the plate."
    r = await get_localizer("gemini-er", base_url=gemini_emu.url, **FAST).localize(scene, INSTR)
    assert r.status == "editor_malformed" and "plate" in r.message


async def test_gemini_er_out_of_range(gemini_emu, scene):
    gemini_emu.er_answer = lambda w, h: '[{"point": [5000, 5000]}]'
    r = await get_localizer("gemini-er", base_url=gemini_emu.url, **FAST).localize(scene, INSTR)
    assert r.status == "editor_malformed"


@pytest.fixture
def chat_emu():
    with OpenAIEmulator(api_key=KEY, require_key=False) as e:
        yield e


async def test_molmo_full_path(chat_emu, scene):
    chat_emu.chat_answer = lambda w, h: ' <point x="25.0" y="75.0" alt="plate">plate</point>'
    r = await get_localizer("molmo", base_url=chat_emu.url, **FAST_NOKEY).localize(scene, INSTR)
    assert_near(r, (0.25 * 639, 0.75 * 479), tol_px=0.01)
    req = chat_emu.requests[0]
    assert req.path == "/v1/chat/completions"
    body = req.json
    assert body["model"] == "allenai/Molmo-7B-D-0924"
    kinds = [c["type"] for c in body["messages"][0]["content"]]
    assert kinds == ["image_url", "text"]
    assert body["messages"][0]["content"][0]["image_url"]["url"].startswith("data:image/png;base64,")
    assert "authorization" not in req.headers      # no key configured: none sent


async def test_molmo_several_close_points_are_merged(chat_emu, scene):
    chat_emu.chat_answer = lambda w, h: '<points x1="50" y1="50" x2="51" y2="50" x3="50" y3="51">p</points>'
    r = await get_localizer("molmo", base_url=chat_emu.url, **FAST).localize(scene, INSTR)
    assert r.ok and abs(r.pixel[0] - 0.5 * 639) < 1


async def test_robopoint_full_path_with_region_points(chat_emu, scene):
    chat_emu.chat_answer = lambda w, h: "[(0.40, 0.50), (0.42, 0.52), (0.44, 0.50), (0.41, 0.49)]"
    r = await get_localizer("robopoint", base_url=chat_emu.url, api_key="rp-secret-key-1234567",
                            **FAST_NOKEY).localize(scene, INSTR)
    assert r.ok
    assert abs(r.pixel[0] - 0.415 * 639) < 2 and abs(r.pixel[1] - 0.50 * 479) < 2
    assert chat_emu.requests[0].headers["authorization"] == "Bearer rp-secret-key-1234567"
    assert "between 0 and 1" in chat_emu.requests[0].json["messages"][0]["content"][1]["text"]
    assert_no_key(r, "rp-secret-key-1234567")


async def test_robopoint_empty_list(chat_emu, scene):
    chat_emu.chat_answer = lambda w, h: "[]"
    r = await get_localizer("robopoint", base_url=chat_emu.url, **FAST).localize(scene, INSTR)
    assert r.status == "no_marker"


async def test_chat_without_choices_is_malformed(chat_emu, scene):
    chat_emu.fail_next(200, {"object": "chat.completion", "choices": []})
    r = await get_localizer("molmo", base_url=chat_emu.url, **FAST).localize(scene, INSTR)
    assert r.status == "editor_malformed"
