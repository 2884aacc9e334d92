"""/api/v1/info and /api/v1/view: what this console is, and which job the 3D view shows."""
from __future__ import annotations

import asyncio
from typing import Any

from fastapi import APIRouter

from ..deps import Auth, ConsoleDep
from ..errors import ApiError, responses
from ..schemas import Info, ViewShow

router = APIRouter(tags=["info"])


def _info(c) -> dict[str, Any]:
    from ..app import VERSION
    return {"version": VERSION, "demo": c.settings.demo, "view3d_url": c.view_url(),
            "sqlite_version": getattr(c.store.store, "sqlite_version", None)}


@router.get("/info", response_model=Info, summary="Console version, demo mode, 3D view URL")
async def info(c: ConsoleDep) -> Any:
    return _info(c)


@router.post("/view", response_model=Info, dependencies=Auth, responses=responses(401, 404, 409),
             summary="Make the 3D view follow this job (the page calls it when it shows a job)")
async def view_show(body: ViewShow, c: ConsoleDep) -> Any:
    if c.bridge is None:
        raise ApiError(409, "unavailable", "the 3D view is not running (started with view3d off, or viser failed)")
    job = await c.engine.get(body.job_id)
    await asyncio.to_thread(c.bridge.show_job, job)
    return _info(c)
