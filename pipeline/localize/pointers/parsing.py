"""Parsers for the pointing models' documented answer formats, tolerant of chatter and fences.

Each returns a list of (x, y) in normalised [0, 1] image coordinates (x right, y down), [] for an
explicit "nothing found", and raises AnswerFormatError when the text holds no readable answer.
"""
from __future__ import annotations

import json
import re
from typing import Any

_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_FENCE = re.compile(r"```[a-zA-Z0-9_-]*\s*\n?(.*?)```", re.S)


class AnswerFormatError(ValueError):
    pass


def strip_fences(text: str) -> str:
    """The content of the first fenced block if there is one (```json ... ```), else the text."""
    m = _FENCE.search(text)
    if m:
        return m.group(1).strip()
    # an unterminated fence (answer cut at max_tokens)
    if text.lstrip().startswith("```"):
        return text.lstrip()[3:].partition("\n")[2].strip()
    return text.strip()


def _first_json_array(text: str) -> Any:
    """Decode the first JSON array in the text (models add prose around it)."""
    dec = json.JSONDecoder()
    for m in re.finditer(r"\[", text):
        try:
            val, _ = dec.raw_decode(text, m.start())
        except ValueError:
            continue
        return val
    raise AnswerFormatError("no JSON list in the answer")


def parse_gemini_points(text: str) -> list[tuple[float, float]]:
    """Gemini Robotics-ER: [{"point": [y, x], "label": ...}, ...] with y, x in 0..1000 (y first!).

    Also reads box_2d [ymin, xmin, ymax, xmax] (its centre) and, failing JSON, "point": [y, x] pairs."""
    body = strip_fences(text)
    try:
        data = _first_json_array(body)
    except AnswerFormatError:
        data = None
    if isinstance(data, dict):
        data = [data]
    pts: list[tuple[float, float]] = []
    if isinstance(data, list):
        if not data:
            return []
        for item in data:
            p = item.get("point") if isinstance(item, dict) else item
            if isinstance(item, dict) and p is None and isinstance(item.get("box_2d"), list) and len(item["box_2d"]) == 4:
                y0, x0, y1, x1 = (float(v) for v in item["box_2d"])
                p = [(y0 + y1) / 2, (x0 + x1) / 2]
            if isinstance(p, (list, tuple)) and len(p) == 2 and all(isinstance(v, (int, float)) for v in p):
                pts.append((float(p[1]) / 1000.0, float(p[0]) / 1000.0))
        if pts:
            return pts
    for m in re.finditer(rf'"point"\s*:\s*\[\s*({_NUM})\s*,\s*({_NUM})\s*\]', body):
        pts.append((float(m.group(2)) / 1000.0, float(m.group(1)) / 1000.0))
    if pts:
        return pts
    if re.fullmatch(r"\s*\[\s*\]\s*", body):
        return []
    raise AnswerFormatError("expected a JSON list of {\"point\": [y, x]} objects")


_MOLMO_TAG = re.compile(r"<points?\b([^>]*)>", re.I)
_MOLMO_XY = re.compile(rf'x(\d*)\s*=\s*"({_NUM})"\s+y\1\s*=\s*"({_NUM})"', re.I)


def parse_molmo_points(text: str) -> list[tuple[float, float]]:
    """Molmo: <point x="63.5" y="44.5" alt="...">...</point> or <points x1=".." y1=".." x2=...>,
    values in percent of width/height. No tag at all means Molmo found nothing ([])."""
    pts: list[tuple[float, float]] = []
    tags = list(_MOLMO_TAG.finditer(text))
    for tag in tags:
        for m in _MOLMO_XY.finditer(tag.group(1)):
            pts.append((float(m.group(2)) / 100.0, float(m.group(3)) / 100.0))
    if tags and not pts:
        raise AnswerFormatError("a <point> tag without readable x/y attributes")
    return pts


_TUPLE = re.compile(rf"\(\s*({_NUM})\s*,\s*({_NUM})\s*\)")


def parse_tuple_points(text: str) -> list[tuple[float, float]]:
    """RoboPoint: [(x1, y1), (x2, y2), ...], normalised 0..1. Also reads [[x, y], ...]."""
    body = strip_fences(text)
    pts = [(float(a), float(b)) for a, b in _TUPLE.findall(body)]
    if pts:
        return pts
    try:
        data = _first_json_array(body)
    except AnswerFormatError:
        data = None
    if isinstance(data, list):
        if not data:
            return []
        pairs = data if isinstance(data[0], (list, tuple)) else [data]
        out = [(float(p[0]), float(p[1])) for p in pairs
               if isinstance(p, (list, tuple)) and len(p) == 2 and all(isinstance(v, (int, float)) for v in p)]
        if out:
            return out
    raise AnswerFormatError("expected a list of (x, y) tuples")
