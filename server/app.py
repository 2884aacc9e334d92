"""The console's FastAPI app: the factory, the lifespan (server/console.py), the one place where
errors become problem details, the 3D view's door, and the operator page at /."""
from __future__ import annotations

import logging
import re
import sys
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import APIRouter, Depends, FastAPI, Request, WebSocket
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException

from .console import Console
from .deps import require_read
from .domain_errors import DomainError
from .errors import ApiError, Problem, problem_of
from .routes import camera, events, info, jobs, localizers, scenes, vehicle
from .settings import ServerSettings

log = logging.getLogger("aermani.console")
STATIC = Path(__file__).resolve().parents[1] / "static"


def _problem_422_in_openapi(app: FastAPI) -> None:
    """Every error, validation included, is a Problem (one shape for clients): say so in OpenAPI
    instead of FastAPI's default HTTPValidationError for 422."""
    from fastapi.openapi.utils import get_openapi

    def openapi():
        if app.openapi_schema:
            return app.openapi_schema
        doc = get_openapi(title=app.title, version=app.version, description=app.description, routes=app.routes)
        comps = doc.setdefault("components", {}).setdefault("schemas", {})
        comps.setdefault("Problem", Problem.model_json_schema(ref_template="#/components/schemas/{model}"))
        ref = {"application/json": {"schema": {"$ref": "#/components/schemas/Problem"}}}
        for ops in doc.get("paths", {}).values():
            for op in ops.values():
                if not isinstance(op, dict):
                    continue
                if "422" in op.get("responses", {}):
                    op["responses"]["422"] = {"description": "Invalid input (the field is named)", "content": ref}
                if "requestBody" in op:
                    op["responses"].setdefault("400", {"description": "The body is not valid JSON / form data", "content": ref})
        comps.pop("HTTPValidationError", None)
        comps.pop("ValidationError", None)
        app.openapi_schema = doc
        return doc

    app.openapi = openapi


def _mount_view3d_door(app: FastAPI, console: Console) -> None:
    """/view3d/...: the 3D view's page and WebSocket, answered by the door once the lifespan made it
    (404 until then, or when the view is off)."""
    @app.get("/view3d/t/{ticket}/", include_in_schema=False)
    async def view3d_page(ticket: str):
        if console.door is None:
            raise ApiError(404, "not_found", "the 3D view is not running on this console")
        # viser's client, static: the ticket matters only to the WebSocket the page then opens
        return HTMLResponse(console.door.client_page(), headers={
            "Cache-Control": "no-store", "Referrer-Policy": "no-referrer", "X-Content-Type-Options": "nosniff"})

    @app.websocket("/view3d/t/{ticket}")
    async def view3d_ws(websocket: WebSocket, ticket: str):
        if console.door is None:
            await websocket.close(code=1008, reason="the 3D view is not running")
            return
        await console.door.relay(websocket, ticket)


def create_app(settings: ServerSettings | None = None) -> FastAPI:
    settings = settings or ServerSettings()
    console = Console(settings)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        await console.start()
        try:
            yield
        finally:
            await console.stop()

    app = FastAPI(title="AERMANI-PLACE console API", version=console.version, lifespan=lifespan,
                  description="Language-guided placement for aerial manipulators: scenes, placement jobs (localize -> "
                              "ground -> object -> refine -> plan), operator override and confirm, the vehicle, and SSE "
                              "event streams. Mutating calls need `Authorization: Bearer <token>`; when the console binds "
                              "beyond loopback, reads need a token too. See docs/api.md, Security.",
                  generate_unique_id_function=lambda r: f"{r.tags[0]}-{r.name}" if r.tags else r.name)
    app.state.console = console
    if settings.cors_origins:
        app.add_middleware(CORSMiddleware, allow_origins=settings.cors_origins, allow_methods=["GET", "POST"],
                           allow_headers=["Authorization", "Content-Type", "Idempotency-Key", "Last-Event-ID"])

    _install_error_handlers(app)
    api = APIRouter(prefix="/api/v1")
    for mod in (camera, scenes, jobs, events, vehicle, localizers, info):
        # reads beyond loopback need a token too (require_read passes everything on loopback)
        api.include_router(mod.router, dependencies=[Depends(require_read)])

    app.include_router(api)
    _mount_view3d_door(app, console)
    _problem_422_in_openapi(app)

    @app.get("/", include_in_schema=False)
    async def index():
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-cache"})

    if STATIC.is_dir():
        app.mount("/static", StaticFiles(directory=STATIC), name="static")
    return app


def _install_error_handlers(app: FastAPI) -> None:
    """Every refusal leaves as one problem-details shape: the engine's domain errors, HTTP's own
    (auth, unknown paths and methods), request validation, and anything unexpected."""
    @app.exception_handler(DomainError)
    async def _domain_error(request: Request, e: DomainError):
        status, body = problem_of(e)
        return JSONResponse(body, status_code=status)

    @app.exception_handler(ApiError)
    async def _api_error(request: Request, e: ApiError):
        return JSONResponse(e.problem(), status_code=e.status, headers=e.headers)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, e: StarletteHTTPException):
        headers = dict(getattr(e, "headers", None) or {})
        if e.status_code == 405:   # every method the path has (from OpenAPI), not only the first route's
            for template, ops in app.openapi().get("paths", {}).items():
                if re.fullmatch(re.sub(r"\{[^/}]+\}", "[^/]+", template), request.url.path):
                    headers["Allow"] = ", ".join(sorted(m.upper() for m in ops))
                    break
        err = ApiError(e.status_code, {404: "not_found", 405: "method_not_allowed"}.get(e.status_code, "http_error"),
                       str(e.detail))
        return JSONResponse(err.problem(), status_code=e.status_code, headers=headers or None)

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, e: RequestValidationError):
        errs = e.errors()
        first = errs[0] if errs else {}
        loc = [str(x) for x in first.get("loc", []) if x not in ("body", "query", "path", "header")]
        field = ".".join(loc) or None
        msg = "; ".join(f"{'.'.join(str(x) for x in er.get('loc', [])[1:]) or 'request'}: {er.get('msg')}" for er in errs[:5])
        return JSONResponse(ApiError(422, "invalid_input", msg, field=field).problem(), status_code=422)

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, e: Exception):
        log.error("unexpected error on %s %s: %s", request.method, request.url.path, e, exc_info=sys.exc_info())
        return JSONResponse(ApiError(500, "internal_error", "the console hit an unexpected error; it is logged on the "
                                                            "server. Nothing was flown.").problem(), status_code=500)
