"""The console's FastAPI app: factory, lifespan (store, scene library, vehicle link, job engine,
3D view), error handlers, and the operator page at /."""
from __future__ import annotations

import asyncio
import logging
import sys
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

import numpy as np
from fastapi import APIRouter, FastAPI, Request, WebSocket
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException

from . import artefacts
from .errors import ApiError, Problem, responses
from .hub import EventHub
from .jobs import JobEngine
from .procs import CpuProcesses
from .scenes import SceneLibrary
from .schemas import Info
from .settings import ServerSettings
from .store import AsyncStore, open_store
from .vehicle_link import SimChild, VehicleManager

log = logging.getLogger("aermani.console")
STATIC = Path(__file__).resolve().parents[1] / "static"


def package_version() -> str:
    """The installed distribution's version (pyproject.toml), one source for the API and the CLI."""
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version("aermani-place")
    except PackageNotFoundError:   # run from a source tree that was never installed
        return "0+unknown"


class ViewBridge:
    """Adapts the engine's moments (a plan, a flight, a position) to the viser view, for the job
    the page shows. Clicks in the 3D view come back as overrides of that job."""

    def __init__(self, console: "Console", view):
        self.c, self.view = console, view
        self.job_id: str | None = None
        self.shown: tuple[str, int] | None = None    # (job, revision) drawn now
        import threading
        self._lock = threading.Lock()                  # the loop and the routes' threads both draw
        self._clicks: set[asyncio.Task] = set()

    def _frame(self, scene_id: str):
        return self.c.scenes.task(scene_id).scene

    def show_job(self, job: dict[str, Any]) -> None:
        """The page asks the view to show this job (any thread)."""
        from .view3d import PlanView
        with self._lock:
            if self.shown is not None and self.shown[0] == job["id"] and self.shown[1] >= job["revision"]:
                self.job_id = job["id"]
                return   # drawn already (when it was planned), or a newer revision is
            task = self.c.scenes.task(job["scene_id"])
            self.view.show_scene(job["scene_id"], task.scene, self.c.scenes.scene_model(job["scene_id"], _scene_cfg()))
            obj = None
            if job.get("result") and task.object is not None:
                from pipeline.objects import object_geometry
                obj = object_geometry(task.object).p_world
            pv = PlanView.from_json(job["id"], job["revision"], job["result"], obj) if job.get("result") else None
            self.view.show_plan(pv)
            self.job_id, self.shown = job["id"], (job["id"], job["revision"])

    def job_planned(self, job: dict[str, Any], result) -> None:
        """A new plan revision (event loop): drawn at once, so the 3D view never lags the page;
        the view follows the job planned last (the page re-asserts its own with POST /view)."""
        from .view3d import PlanView
        with self._lock:
            if self.shown is not None and self.shown[0] == job["id"] and self.shown[1] >= job["revision"]:
                return
            try:
                task = self.c.scenes.task(job["scene_id"])
                self.view.show_scene(job["scene_id"], task.scene, result.scene_model)
                self.view.show_plan(PlanView.from_result(job["id"], job["revision"], result))
                self.job_id, self.shown = job["id"], (job["id"], job["revision"])
            except Exception:  # noqa: BLE001 - the 3D view must never break planning
                log.exception("3D view update failed")

    def flight_started(self, job_id: str) -> None:
        if self.job_id == job_id:
            self.view.clear_flight()

    def vehicle_moved(self, p_body_world, p_gripper_world) -> None:
        try:
            self.view.update_vehicle(np.asarray(p_body_world), np.asarray(p_gripper_world))
        except Exception:  # noqa: BLE001
            log.exception("3D view vehicle update failed")

    def on_click_ray(self, ray_origin_world, ray_direction_world, session: str) -> None:
        """Event loop (the 3D view's door): a click of an authenticated 3D view session -> ray cast
        (a thread) -> pixel -> override of the shown job, recorded as made by that session."""
        job_id = self.job_id
        if job_id is None:
            return
        from pipeline.geometry import project_world

        async def go():
            try:
                p_world = await asyncio.to_thread(self.view.handle_click_ray, ray_origin_world, ray_direction_world)
                if p_world is None:
                    return     # the ray hit nothing
                job = await self.c.engine.get(job_id)
                frame = self._frame(job["scene_id"])
                uv, z = project_world(np.asarray(p_world, float)[None], frame.intrinsics, frame.T_world_cam)
                if z[0] <= 0:
                    return
                await self.c.engine.override(job_id, [float(uv[0, 0]), float(uv[0, 1])], via="3d", session=session)
            except ApiError as e:
                await self.c.engine.emit(job_id, "notice", {"message": f"3D click not used: {e.detail}"}, persist=False)
            except Exception:  # noqa: BLE001
                log.exception("3D click override failed")

        task = asyncio.ensure_future(go())
        self._clicks.add(task)               # held until done (the loop keeps only weak references)
        task.add_done_callback(self._clicks.discard)


def _scene_cfg():
    from pipeline.place import PlaceConfig
    return PlaceConfig().scene


class Console:
    """Everything the routes reach through `request.app.state.console`."""

    def __init__(self, settings: ServerSettings):
        self.settings = settings
        self.token = settings.ensure_token()
        self.read_token = settings.ensure_read_token()
        self.version = package_version()
        self.door = None       # the 3D view's one door (server/view3d_door.py), when the view runs
        self.hub = EventHub()
        self.loop: asyncio.AbstractEventLoop | None = None
        self.sim: SimChild | None = None
        self.view = None
        self.bridge: ViewBridge | None = None
        self.announce = None    # set by `serve`: prints the URL once everything is up

    async def start(self) -> None:
        s = self.settings
        self.loop = asyncio.get_running_loop()
        # One small pool for every CPU-bound thread (backends' image decoding and marker detection
        # via to_thread, and the engine's ground..plan stages): more threads than cores only
        # queue the event loop behind them for the GIL, and the API must answer while jobs compute.
        from concurrent.futures import ThreadPoolExecutor
        self.cpu_pool = ThreadPoolExecutor(max_workers=s.cpu_workers, thread_name_prefix="cpu")
        self.loop.set_default_executor(self.cpu_pool)
        # The backends' answers (decode + marker detection, the largest CPU cost of a model job) go to
        # worker processes: in threads, 20 answers at once held the GIL against the event loop
        # (GET p99 90-160 ms); warmed now so the first job does not pay the imports.
        self.cpu_procs = CpuProcesses(s.cpu_workers) if s.cpu_processes else None
        if self.cpu_procs is not None:
            await asyncio.to_thread(self.cpu_procs.warm)
        self.hub.bind(self.loop)
        s.data_dir.mkdir(parents=True, exist_ok=True)
        if s.demo:
            from .demo import ensure_demo_library
            await asyncio.to_thread(ensure_demo_library, s.scenes_path)
        self.scenes = SceneLibrary(s.scenes_path, s.max_image_megapixels)
        self.store = AsyncStore(open_store(s.db_url))
        self.vehicle = VehicleManager(self.hub, s.abort_action, is_simulated=s.demo)
        if s.view3d:
            try:
                import secrets

                from .view3d import View3D
                # loopback only, and only for the console's relay (the secret): the browser comes in
                # through /view3d/ on the console's own origin, with a ticket
                upstream_secret = secrets.token_urlsafe(32)
                self.view = View3D(host="127.0.0.1", port=s.view3d_port, max_scene_points=s.view3d_max_points,
                                   upstream_secret=upstream_secret)
            except Exception as e:  # noqa: BLE001 - the console works without the 3D view
                log.warning("3D view disabled: %s", e)
                self.view = None
        self.engine = JobEngine(self.store, self.scenes, self.vehicle, self.hub, s.data_dir, s.model_concurrency,
                                s.cpu_workers, simulated_drop=s.demo, cpu_pool=self.cpu_pool, cpu_procs=self.cpu_procs)
        if self.view is not None:
            from .view3d_door import View3DDoor
            self.bridge = ViewBridge(self, self.view)
            self.engine.view = self.bridge
            self.view.enable_clicks()     # the client sends clicks; the door takes them out of the stream
            self.door = View3DDoor(self.view.port, upstream_secret, self.bridge.on_click_ray, s.allowed_origins)
        interrupted = await self.engine.recover()
        if interrupted:
            log.warning("interrupted at restart (not resumed): %s", ", ".join(interrupted))
        url = None
        if s.demo:
            self.sim = await asyncio.to_thread(SimChild(s.data_dir, s.demo_vehicle_port).start)
            url = self.sim.url
        elif s.vehicle_url:
            url = s.vehicle_url
        if url:
            try:
                await self.vehicle.connect(url, simulated=s.demo)
            except ApiError as e:
                log.warning("vehicle not connected at start: %s", e.detail)
        if self.announce is not None:
            self.announce()

    async def stop(self) -> None:
        self.hub.close_all()
        await self.engine.shutdown()
        await self.vehicle.close()
        if self.sim is not None:
            await asyncio.to_thread(self.sim.stop)
        if self.view is not None:
            try:
                self.view.stop()
            except Exception:  # noqa: BLE001
                pass
        self.store.close()
        if self.cpu_procs is not None:
            self.cpu_procs.shutdown()
        self.cpu_pool.shutdown(wait=False, cancel_futures=True)

    def view_url(self) -> str | None:
        """Where the 3D view is: a path on the console's own origin (the page adds a ticket)."""
        return None if self.door is None else "/view3d/"

    # -- helpers the routes call (CPU, run in threads)
    def overlay_png(self, job: dict[str, Any], revision: int) -> bytes:
        import cv2
        rev = self.store.call_sync("get_revision", job["id"], revision) if revision else None
        edited = self.engine.jobs_dir / job["id"] / "edited.png"
        if edited.is_file():
            from pipeline.task import read_color
            img = read_color(edited, "edited")
        else:
            img = self.scenes.task(job["scene_id"]).scene.color
        if rev is None and not edited.is_file():
            raise ApiError(404, "not_found", f"job {job['id']} has no localization yet")
        pixel = (rev or {}).get("pixel")
        det = (rev or {}).get("detection") or {}
        cands = [b.get("pixel") for b in det.get("blobs") or [] if isinstance(b, dict) and b.get("pixel")]
        h, w = self.scenes.task(job["scene_id"]).scene.color.shape[:2]
        if img.shape[:2] != (h, w):
            img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
        out = artefacts.marker_overlay(img, pixel, (rev or {}).get("status") or "no plan", cands)
        ok, buf = cv2.imencode(".png", cv2.cvtColor(out, cv2.COLOR_RGB2BGR))
        return buf.tobytes()

    def scene_ply(self, scene_id: str) -> bytes:
        p, col = artefacts.scene_cloud(self.scenes.task(scene_id).scene)
        return artefacts.ply_bytes(p, col)

    async def segment(self, scene_id: str, body) -> dict[str, Any]:
        from pipeline.errors import InputError
        from pipeline.segment import SegmentPrompt, available_segmenters, get_segmenter
        frame = await asyncio.to_thread(self.scenes.object_frame, scene_id)
        if body.backend not in available_segmenters():
            raise ApiError(422, "invalid_input", f"unknown segmenter {body.backend!r}; available: "
                                                 f"{', '.join(available_segmenters())}", field="backend")
        try:
            prompt = SegmentPrompt(points=[tuple(p) for p in body.points], box=tuple(body.box) if body.box else None,
                                   text=body.text)
            res = await get_segmenter(body.backend).segment(frame, prompt)
        except InputError as e:
            raise ApiError(422, "invalid_input", str(e), field=e.field) from None
        saved = False
        if res.ok and body.save:
            await asyncio.to_thread(self.scenes.save_mask, scene_id, res.mask)
            saved = True
        return {"scene_id": scene_id, "status": str(res.status), "message": res.message, "backend": res.backend,
                "score": res.score, "saved": saved, "mask_pixels": int(res.mask.sum()) if res.mask is not None else 0,
                "mask_url": f"/api/v1/scenes/{scene_id}/images/object_mask.png" if saved else None,
                "overlay_url": f"/api/v1/scenes/{scene_id}/images/object_mask_overlay.png" if saved else None,
                "timings_ms": {k: round(float(v), 2) for k, v in (res.timings_ms or {}).items()}}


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

    @app.exception_handler(ApiError)
    async def _api_error(request: Request, e: ApiError):
        return JSONResponse(e.problem(), status_code=e.status, headers=e.headers)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, e: StarletteHTTPException):
        headers = dict(getattr(e, "headers", None) or {})
        if e.status_code == 405:   # every method the path has (from OpenAPI), not only the first route's
            import re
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

    from fastapi import Depends

    from .deps import require_read
    from .routes import events, info, jobs, localizers, scenes, vehicle
    api = APIRouter(prefix="/api/v1")
    for mod in (scenes, jobs, events, vehicle, localizers, info):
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
    _ = Problem
    return app
