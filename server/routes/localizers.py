"""/api/v1/localizers: the registered backends, whether each is configured (never a key)."""
from __future__ import annotations

import asyncio
from typing import Any

from fastapi import APIRouter

from ..schemas import LocalizerList

router = APIRouter(prefix="/localizers", tags=["localizers"])

NEEDS = {"click": "a click on the scene image (POST /jobs/{id}/override, or config.pixel)",
         "replay": "a scene with a stored edit (has_edit)", "consensus": "config.backend and config.n"}


def _rows() -> list[dict[str, Any]]:
    from pipeline.localize.base import available_localizers
    from pipeline.localize.catalog import describe, kind_of
    out = []
    for name in available_localizers():
        d = describe(name)
        conf = d.get("configured")
        out.append({"name": name, "description": d.get("description", ""), "kind": kind_of(name),
                    "configured": True if conf == "n/a" else bool(conf), "key_env": d.get("key_env"),
                    "model": d.get("model"), "needs": NEEDS.get(name)})
    return out


@router.get("", response_model=LocalizerList, summary="Registered localizers and whether each is configured")
async def list_localizers() -> Any:
    return {"localizers": await asyncio.to_thread(_rows)}
