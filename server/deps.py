"""Dependencies shared by the routers: the console's parts as typed parameters, and the token checks.

A route names what it talks to (`engine: EngineDep`, `scenes: ScenesDep`, ...); tests can swap any
of them through `app.dependency_overrides`."""
from __future__ import annotations

import secrets
from typing import Annotated

from fastapi import Depends, Header, Request

from .console import Console
from .errors import ApiError
from .hub import EventHub
from .jobs import JobEngine
from .moves import Moves
from .scenes import SceneLibrary
from .settings import ServerSettings
from .store import AsyncStore
from .tasks import TaskRunner
from .vehicle_link import VehicleManager


def get_console(request: Request) -> Console:
    return request.app.state.console


def get_engine(request: Request) -> JobEngine:
    return request.app.state.console.engine


def get_store(request: Request) -> AsyncStore:
    return request.app.state.console.store


def get_scenes(request: Request) -> SceneLibrary:
    return request.app.state.console.scenes


def get_vehicle(request: Request) -> VehicleManager:
    return request.app.state.console.vehicle


def get_moves(request: Request) -> Moves:
    return request.app.state.console.moves


def get_tasks(request: Request) -> TaskRunner:
    return request.app.state.console.tasks


def get_hub(request: Request) -> EventHub:
    return request.app.state.console.hub


def get_settings(request: Request) -> ServerSettings:
    return request.app.state.console.settings


ConsoleDep = Annotated[Console, Depends(get_console)]
EngineDep = Annotated[JobEngine, Depends(get_engine)]
StoreDep = Annotated[AsyncStore, Depends(get_store)]
ScenesDep = Annotated[SceneLibrary, Depends(get_scenes)]
VehicleDep = Annotated[VehicleManager, Depends(get_vehicle)]
MovesDep = Annotated[Moves, Depends(get_moves)]
HubDep = Annotated[EventHub, Depends(get_hub)]
TasksDep = Annotated[TaskRunner, Depends(get_tasks)]
SettingsDep = Annotated[ServerSettings, Depends(get_settings)]


def require_token(request: Request, authorization: Annotated[str | None, Header()] = None) -> None:
    """Every mutating call needs `Authorization: Bearer <token>` (printed by `serve` at start)."""
    token = request.app.state.console.token
    if not authorization or not authorization.startswith("Bearer "):
        raise ApiError(401, "unauthorized", "this call changes state: send 'Authorization: Bearer <token>' "
                                            "(the token `aermani-place serve` printed with the URL)",
                       headers={"WWW-Authenticate": "Bearer"})
    if not secrets.compare_digest(authorization[7:].strip().encode(), token.encode()):
        raise ApiError(401, "unauthorized", "the bearer token is wrong: use the one `aermani-place serve` printed",
                       headers={"WWW-Authenticate": "Bearer"})


Auth = [Depends(require_token)]


READ_COOKIE = "aermani_read"


def _bearer(authorization: str | None) -> str | None:
    if authorization and authorization.startswith("Bearer "):
        return authorization[7:].strip()
    return None


def _same(a: str | None, b: str) -> bool:
    return a is not None and secrets.compare_digest(a.encode(), b.encode())


def require_read(request: Request, authorization: Annotated[str | None, Header(include_in_schema=False)] = None) -> None:
    """Reads (GETs, SSE, images) when the console is reachable from the network: the operator's
    token, the read-only token, or the read cookie that `POST /api/v1/session` sets (a browser cannot
    put a header on an EventSource or an <img>). On loopback, reads stay open."""
    c = request.app.state.console
    if not c.settings.reads_protected:
        return
    given = _bearer(authorization)
    if _same(given, c.token) or _same(given, c.read_token) or _same(request.cookies.get(READ_COOKIE), c.read_token):
        return
    raise ApiError(401, "unauthorized", "reads need a token on this console (it is reachable beyond this machine, or "
                                        "sits behind a proxy): send 'Authorization: Bearer <token>', the operator's "
                                        "or the read-only one `aermani-place serve` printed",
                   headers={"WWW-Authenticate": "Bearer"})


def session_role(request: Request, authorization: str | None) -> str:
    """'operator' or 'watcher' for a bearer token; 401 otherwise."""
    c = request.app.state.console
    given = _bearer(authorization)
    if _same(given, c.token):
        return "operator"
    if _same(given, c.read_token):
        return "watcher"
    raise ApiError(401, "unauthorized", "send 'Authorization: Bearer <token>' (the operator's or the read-only token)",
                   headers={"WWW-Authenticate": "Bearer"})


Read = [Depends(require_read)]
