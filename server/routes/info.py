"""/api/v1/info, /session, /view and /view3d/ticket: what this console is, who the caller is, and
the 3D view (which job it shows; a ticket to open it)."""
from __future__ import annotations

import asyncio
from typing import Annotated, Any

from fastapi import APIRouter, Header, Request, Response

from .. import phases
from ..console import Console
from ..deps import READ_COOKIE, Auth, ConsoleDep, EngineDep, session_role
from ..domain_errors import InvalidInput, Unavailable
from ..errors import responses
from ..schemas import Info, SessionInfo, ViewShow, ViewTicket

VIEW_OFF = "the 3D view is not running (started with view3d off, or viser failed)"

router = APIRouter(tags=["info"])


def _info(c: Console) -> dict[str, Any]:
    s = c.settings
    return {"version": c.version, "demo": s.demo, "view3d": c.door is not None,
            "view3d_url": c.view_url(), "bind": "loopback" if s.loopback else "network",
            "reads_protected": s.reads_protected,
            "auth": ("Bearer token on every mutating call (POST); reads (GET, SSE, images) need the operator's token, "
                     "the read-only token or the session cookie" if s.reads_protected else
                     "Bearer token on every mutating call (POST); reads are open on this loopback interface"),
            "sqlite_version": c.store.sqlite_version,
            "phases": phases.phase_list(), "colours": phases.colour_map()}


@router.get("/info", response_model=Info, responses=responses(401), summary="Console version, demo mode, access mode")
async def info(c: ConsoleDep) -> Any:
    return _info(c)


@router.post("/session", response_model=SessionInfo, responses=responses(401),
             summary="Start a browser session: sets the read cookie (HttpOnly) so the page's event streams and "
                     "images load where reads are protected")
async def session(request: Request, response: Response, c: ConsoleDep,
                  authorization: Annotated[str | None, Header()] = None) -> Any:
    role = session_role(request, authorization)
    response.set_cookie(READ_COOKIE, c.read_token, httponly=True, samesite="strict", path="/api/v1",
                        secure=request.url.scheme == "https")
    return {"role": role, "reads_protected": c.settings.reads_protected,
            "bind": "loopback" if c.settings.loopback else "network"}


@router.post("/view", response_model=Info, dependencies=Auth, responses=responses(401, 404, 409, 422),
             summary="Make the 3D view follow this job, or show a scene (the page calls it when it shows one)")
async def view_show(body: ViewShow, c: ConsoleDep, engine: EngineDep) -> Any:
    if c.bridge is None:
        raise Unavailable(VIEW_OFF)
    if body.job_id is None:
        if body.scene_id is None:
            raise InvalidInput("give job_id or scene_id", field="job_id")
        await asyncio.to_thread(c.scenes.path, body.scene_id)   # 404 for an unknown scene
        await asyncio.to_thread(c.bridge.scene_selected, body.scene_id)
        return _info(c)
    job = await engine.get(body.job_id)
    await asyncio.to_thread(c.bridge.show_job, job)
    return _info(c)


@router.post("/view3d/ticket", response_model=ViewTicket, dependencies=Auth, responses=responses(401, 409),
             summary="A short-lived ticket that opens the 3D view (a browser cannot send the bearer token on a "
                     "WebSocket): load `path` in the page's frame within `expires_in_s`")
async def view_ticket(c: ConsoleDep) -> Any:
    if c.door is None:
        raise Unavailable(VIEW_OFF)
    from ..view3d_door import RECONNECT_GRACE_S, TICKET_TTL_S
    t = c.door.tickets.issue()
    return {"path": f"/view3d/t/{t.secret}/", "session": t.session, "expires_in_s": TICKET_TTL_S,
            "reconnect_grace_s": RECONNECT_GRACE_S}
