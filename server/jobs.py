"""The job engine: placement jobs as an explicit state machine, no HTTP in it.

    created --localize--> localizing --localized--> planned --present--> awaiting_confirmation
       |                      |   \\--fail--> failed            \\--fail--> failed        |
       |--override--> planned  \\--override--> planned                                   |--confirm--> executing
                                                                                          |--override--> planned
    executing --finish--> done | --fail--> failed | --abort--> aborted
    failed / interrupted --override--> planned (a click rescues a failed localization; a new
    plan revision always needs a new confirm); any resting state --abort--> aborted;
    localizing / planned / executing --interrupt--> interrupted (server restart; never resumed).

TRANSITIONS below is the only place these rules live: `allowed_actions` for the page, the 409s
of the API and the engine's own moves all read it. Every move is a compare-and-set in the store
and is recorded with its time; a new plan revision is stored before the job moves.

Work placement: model calls are async on the loop (bounded by a semaphore); the CPU stages
(ground .. plan) run on a small thread pool; the scene model is built once per scene
(SceneLibrary caches it), so an override costs ground + object + refine + plan only.
"""
from __future__ import annotations

import asyncio
import json
import logging
import time
import uuid
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import InputError, Status
from pipeline.localize.base import LocalizationResult, available_localizers, get_localizer
from pipeline.place import STAGES, PlaceConfig, place
from pipeline.plan import PlanConfig

from . import artefacts
from .errors import ApiError
from .hub import EventHub
from .scenes import EDIT_FILE, SceneLibrary
from .store import AsyncStore, StaleState
from .vehicle_link import PERSISTED_KINDS, VehicleManager

log = logging.getLogger("aermani.console.jobs")


class JobState(str, Enum):
    CREATED = "created"
    LOCALIZING = "localizing"
    PLANNED = "planned"
    AWAITING_CONFIRMATION = "awaiting_confirmation"
    EXECUTING = "executing"
    DONE = "done"
    FAILED = "failed"
    ABORTED = "aborted"
    INTERRUPTED = "interrupted"

    def __str__(self) -> str:
        return self.value


S = JobState
TRANSITIONS: dict[tuple[JobState, str], JobState] = {
    (S.CREATED, "localize"): S.LOCALIZING,
    (S.CREATED, "override"): S.PLANNED,
    (S.CREATED, "abort"): S.ABORTED,
    (S.LOCALIZING, "localized"): S.PLANNED,
    (S.LOCALIZING, "override"): S.PLANNED,       # a click while the model thinks: the click wins
    (S.LOCALIZING, "fail"): S.FAILED,
    (S.LOCALIZING, "abort"): S.ABORTED,
    (S.LOCALIZING, "interrupt"): S.INTERRUPTED,
    (S.PLANNED, "present"): S.AWAITING_CONFIRMATION,
    (S.PLANNED, "fail"): S.FAILED,
    (S.PLANNED, "interrupt"): S.INTERRUPTED,
    (S.AWAITING_CONFIRMATION, "override"): S.PLANNED,
    (S.AWAITING_CONFIRMATION, "confirm"): S.EXECUTING,
    (S.AWAITING_CONFIRMATION, "abort"): S.ABORTED,
    (S.EXECUTING, "finish"): S.DONE,
    (S.EXECUTING, "fail"): S.FAILED,
    (S.EXECUTING, "abort"): S.ABORTED,
    (S.EXECUTING, "interrupt"): S.INTERRUPTED,
    (S.FAILED, "override"): S.PLANNED,
    (S.FAILED, "abort"): S.ABORTED,
    (S.INTERRUPTED, "override"): S.PLANNED,
    (S.INTERRUPTED, "abort"): S.ABORTED,
}
# the operator-facing actions (the rest are the engine's own moves)
ACTIONS = ("override", "confirm", "abort")
FINAL_STATES = frozenset({S.DONE, S.ABORTED})          # nothing more can happen to the job
ACTIVE_STATES = frozenset({S.LOCALIZING, S.PLANNED, S.EXECUTING})   # work in flight: interrupted by a restart
EXECUTION_FINAL = {"done": "finish", "aborted": "abort"}   # executor status -> event (anything else: fail)
DURABLE_EVENTS = frozenset({"confirm", "finish", "fail", "abort", "interrupt"})   # fsync'd (synchronous=FULL)
SECRET_WORDS = ("key", "token", "secret", "password", "authorization")


def allowed(state: str, event: str) -> JobState | None:
    try:
        return TRANSITIONS.get((JobState(state), event))
    except ValueError:
        return None


def allowed_actions(state: str) -> list[str]:
    acts = [a for a in ACTIONS if allowed(state, a) is not None]
    if state == S.EXECUTING:
        acts.append("abort")  # aborting a flight goes through the executor; the outcome moves the job
    return sorted(set(acts), key=ACTIONS.index)


def is_terminal(state: str) -> bool:
    return state in FINAL_STATES


def _r(a, nd: int = 5):
    return None if a is None else [round(float(x), nd) for x in a]


class JobEngine:
    def __init__(self, store: AsyncStore, scenes: SceneLibrary, vehicle: VehicleManager, hub: EventHub,
                 data_dir: Path, model_concurrency: int = 32, cpu_workers: int = 2, view=None,
                 simulated_drop: bool = False, cpu_pool: ThreadPoolExecutor | None = None, cpu_procs=None):
        self.store, self.scenes, self.vehicle, self.hub = store, scenes, vehicle, hub
        self.data_dir = Path(data_dir)
        self.jobs_dir = self.data_dir / "jobs"
        self.jobs_dir.mkdir(parents=True, exist_ok=True)
        self._model_sem = asyncio.Semaphore(model_concurrency)
        self._own_cpu = cpu_pool is None  # the console's pool is the loop's default executor: it closes it
        self._cpu = cpu_pool or ThreadPoolExecutor(max_workers=cpu_workers, thread_name_prefix="cpu")
        self.cpu_procs = cpu_procs  # a process pool for the backends' decode + detection (None: threads)
        self._tasks: dict[str, asyncio.Task] = {}
        self._locks: dict[str, asyncio.Lock] = {}
        self._flights: dict[str, dict[str, Any]] = {}
        self._localizers: dict[tuple, Any] = {}
        self.view = view
        self.simulated_drop = simulated_drop
        vehicle.add_listener(self._on_vehicle_event)

    # ------------------------------------------------------------------ helpers
    def _lock(self, job_id: str) -> asyncio.Lock:
        return self._locks.setdefault(job_id, asyncio.Lock())

    def job_dir(self, job_id: str) -> Path:
        d = self.jobs_dir / job_id
        d.mkdir(parents=True, exist_ok=True)
        return d

    async def _cpu_call(self, fn, *args, **kw):
        return await asyncio.get_running_loop().run_in_executor(self._cpu, lambda: fn(*args, **kw))

    async def get(self, job_id: str) -> dict[str, Any]:
        if not isinstance(job_id, str) or not job_id or len(job_id) > 64:
            raise ApiError(404, "not_found", f"no job {job_id!r}")
        job = await self.store.call("get_job", job_id)
        if job is None:
            raise ApiError(404, "not_found", f"no job {job_id!r}: list jobs with GET /api/v1/jobs")
        return job

    async def job_view(self, job_id: str) -> tuple[dict[str, Any], list[dict[str, Any]], list[dict[str, Any]]]:
        """The job, its transitions and its revisions' summaries, read in one store call."""
        if not isinstance(job_id, str) or not job_id or len(job_id) > 64:
            raise ApiError(404, "not_found", f"no job {job_id!r}")
        job, history, revisions = await self.store.call("job_view", job_id)
        if job is None:
            raise ApiError(404, "not_found", f"no job {job_id!r}: list jobs with GET /api/v1/jobs")
        return job, history, revisions

    async def emit(self, job_id: str, kind: str, data: dict[str, Any], persist: bool = True) -> None:
        ev_id = await self.store.call("add_event", job_id, kind, data) if persist else None
        self.hub.publish(job_id, {"id": ev_id, "kind": kind, "data": data})

    async def _move(self, job: dict[str, Any], event: str, detail: str = "", updates: dict | None = None,
                    revision: int | None = None) -> dict[str, Any]:
        to = allowed(job["state"], event)
        if to is None:
            raise ApiError(409, "conflict", f"cannot {event} a job that is {job['state']}", state=job["state"])
        durable = event in DURABLE_EVENTS
        try:
            new = await self.store.call("transition", job["id"], job["state"], str(to), event, detail, updates or {}, revision,
                                        durable)
        except StaleState as e:
            raise ApiError(409, "conflict", f"the job moved to {e.current} meanwhile; reload it", state=e.current) from None
        await self.emit(job["id"], "state", {"from": job["state"], "to": str(to), "event": event, "detail": detail,
                                             "job": self.public(new)})
        return new

    def public(self, job: dict[str, Any]) -> dict[str, Any]:
        """The job as the API returns it (never a key or token; arrays already JSON)."""
        out = dict(job)
        out["url"] = f"/api/v1/jobs/{job['id']}"
        out["terminal"] = is_terminal(job["state"])
        out["allowed_actions"] = allowed_actions(job["state"])
        return out

    # ------------------------------------------------------------------ create
    def _place_config(self, opts: dict[str, Any]) -> PlaceConfig:
        plan = PlanConfig()
        kw = {}
        if opts.get("h_offset_m") is not None:
            kw["h_offset_m"] = float(opts["h_offset_m"])
        if opts.get("release_delta_m") is not None:
            kw["release_delta_m"] = float(opts["release_delta_m"])
        if opts.get("clearance_m") is not None:
            kw["clearance_m"] = float(opts["clearance_m"])
        cfg = PlaceConfig(plan=replace(plan, **kw))
        if opts.get("object_size_m") is not None:
            cfg = replace(cfg, default_object_size_m=tuple(float(x) for x in opts["object_size_m"]))
        return cfg

    def _make_localizer(self, name: str, config: dict[str, Any], scene_id: str):
        """The backend for (name, config), built once and reused by every job that asks for the
        same: a backend owns an HTTP client (connection pool, TLS context), and building one costs
        tens of ms of CPU on the event loop (loading the CA bundle) - per job, that stalled the API."""
        key = (name, json.dumps(config, sort_keys=True, default=str), scene_id if name == "replay" else None)
        hit = self._localizers.get(key)
        if hit is not None:
            return hit
        loc = self._build_localizer(name, config, scene_id)
        if self.cpu_procs is not None and hasattr(loc, "cpu_executor"):
            loc.cpu_executor = self.cpu_procs  # decode + marker detection in the worker processes
        self._localizers[key] = loc
        while len(self._localizers) > 64:
            self._localizers.pop(next(iter(self._localizers)))
        return loc

    def _build_localizer(self, name: str, config: dict[str, Any], scene_id: str):
        if name not in available_localizers():
            raise ApiError(422, "invalid_input", f"unknown localizer {name!r}; available: {', '.join(available_localizers())}",
                           field="localizer.name")
        for k in config:
            if any(w in k.lower() for w in SECRET_WORDS):
                raise ApiError(422, "invalid_input", f"localizer.config.{k}: keys and tokens come from the server's "
                                                     "environment only, never from a request", field=f"localizer.config.{k}")
        for k in ("base_url", "url", "endpoint"):
            if k in config:
                raise ApiError(422, "invalid_input", f"localizer.config.{k}: a backend's address is set in the server's "
                                                     f"environment (e.g. AERMANI_{name.upper().replace('-', '_')}_BASE_URL), "
                                                     "so a request can never send a key elsewhere", field=f"localizer.config.{k}")
        cfg = dict(config)
        if name == "replay":
            if "folder" in cfg:
                raise ApiError(422, "invalid_input", "replay uses the scene's stored edit; 'folder' cannot be set over the API",
                               field="localizer.config.folder")
            if not self.scenes.has_edit(scene_id):
                raise ApiError(422, "invalid_input", f"scene {scene_id!r} has no stored edit ({EDIT_FILE}) to replay",
                               field="localizer.name")
            cfg["folder"] = str(self.scenes.path(scene_id))
        if name == "click":
            cfg.pop("pixel", None)  # the pixel travels in the context
        try:
            loc = get_localizer(name, **cfg)
            self._check_known_options(name, loc, config)
            return loc
        except ApiError:
            raise
        except InputError as e:
            raise ApiError(422, "invalid_input", str(e), field=f"localizer.config.{e.field}") from None
        except TypeError as e:
            raise ApiError(422, "invalid_input", f"localizer {name!r} does not take that config: {e}",
                           field="localizer.config") from None
        except Exception as e:  # noqa: BLE001 - a backend's settings validation
            raise ApiError(422, "invalid_input", f"localizer {name!r}: {e}", field="localizer.config") from None

    @staticmethod
    def _check_known_options(name: str, loc, config: dict[str, Any]) -> None:
        """Backends ignore settings they do not know; an operator's typo must not be ignored."""
        import inspect
        known: set[str] = set()
        st = getattr(loc, "settings", None)
        if st is not None:
            known |= set(type(st).model_fields)
        try:
            known |= set(inspect.signature(type(loc).__init__).parameters) - {"self", "kwargs", "overrides", "settings"}
        except (TypeError, ValueError):
            return
        if name == "click":
            known.add("pixel")
        unknown = sorted(set(config) - known)
        if unknown and known:
            raise ApiError(422, "invalid_input", f"localizer {name!r} has no option {', '.join(unknown)}; "
                                                 f"it takes: {', '.join(sorted(known - {'api_key'}))}", field="localizer.config")

    async def create(self, req: dict[str, Any], idempotency_key: str | None = None) -> tuple[dict[str, Any], bool]:
        """Returns (job, created). Validation errors are ApiErrors before anything is stored."""
        if idempotency_key:
            old = await self.store.call("get_job_by_key", idempotency_key)
            if old is not None:
                if old.get("request") != req:
                    raise ApiError(422, "idempotency_mismatch", "this Idempotency-Key was used with a different request",
                                   field="Idempotency-Key")
                return old, False
        scene_id = req["scene_id"]
        task = await self._cpu_call(self.scenes.task, scene_id)
        loc = req.get("localizer") or {"name": "click", "config": {}}
        name, config = loc["name"], dict(loc.get("config") or {})
        pixel = config.get("pixel") if name == "click" else None
        if pixel is not None:
            from pipeline.localize.click import validate_pixel
            try:
                validate_pixel(pixel, task.scene.width, task.scene.height, "localizer.config.pixel")
            except InputError as e:
                raise ApiError(422, "invalid_input", str(e), field=e.field) from None
        self._make_localizer(name, config, scene_id)
        instruction = (req.get("instruction") or task.instruction or "").strip()
        if not instruction:
            raise ApiError(422, "invalid_input", "give an instruction (the scene has none stored)", field="instruction")
        job = {"id": uuid.uuid4().hex[:12], "state": str(S.CREATED), "scene_id": scene_id, "instruction": instruction,
               "localizer": {"name": name, "config": config}, "options": req.get("options") or {},
               "request": req, "status": None, "message": "created", "stage": None, "stages": {},
               "pixel": None, "p_init_world": None, "p_star_world": None, "localization": None, "result": None,
               "execution": None, "replay_of": req.get("replay_of")}
        try:
            job = await self.store.call("create_job", job, idempotency_key)
        except Exception as e:  # noqa: BLE001 - UNIQUE race on the key: the other request wins
            if idempotency_key and "UNIQUE" in str(e):
                old = await self.store.call("get_job_by_key", idempotency_key)
                if old is not None:
                    return old, False
            raise
        await self.emit(job["id"], "state", {"from": None, "to": job["state"], "event": "create", "detail": "",
                                             "job": self.public(job)})
        if name == "click" and pixel is None:
            job = await self.store.call("update_doc", job["id"], {"message": "waiting for a click on the scene image "
                                                                              "(Click mode: the click is the localization)"})
        else:
            job = await self._move(job, "localize", f"{name} localizer")
            self._tasks[job["id"]] = asyncio.create_task(self._localize(job["id"]))
        return job, True

    # ------------------------------------------------------------------ localization
    async def _localize(self, job_id: str) -> None:
        try:
            job = await self.get(job_id)
            task = await self._cpu_call(self.scenes.task, job["scene_id"])
            name, config = job["localizer"]["name"], dict(job["localizer"]["config"])
            loc = self._make_localizer(name, config, job["scene_id"])
            ctx: dict[str, Any] = {"task_id": "edited" if name == "replay" else job["scene_id"]}
            if name == "click":
                ctx["pixel"] = config.get("pixel")
            await self.emit(job_id, "stage", {"stage": "localize", "state": "running", "backend": name})
            t0 = time.perf_counter()
            async with self._model_sem:
                res: LocalizationResult = await loc.localize(task.scene.color, job["instruction"], **ctx)
            ms = (time.perf_counter() - t0) * 1e3
            edited, png = res.evidence.get("edited_image"), res.evidence.get("edited_png")
            if isinstance(png, bytes):  # the provider's own PNG is the edit as detected: stored as it came
                await self._cpu_call(artefacts.write_bytes, self.job_dir(job_id) / "edited.png", png)
            elif isinstance(edited, np.ndarray):
                await self._cpu_call(artefacts.write_png, self.job_dir(job_id) / "edited.png", edited)
            async with self._lock(job_id):
                job = await self.get(job_id)
                if job["state"] != S.LOCALIZING:
                    return  # overridden or aborted meanwhile: the click or the abort won
                await self.emit(job_id, "stage", {"stage": "localize", "state": "done" if res.ok else "failed", "ms": round(ms, 1),
                                                  "status": str(res.status)})
                await self._plan_locked(job, localization=res, source=name, event="localized", localize_ms=ms)
        except asyncio.CancelledError:
            raise
        except ApiError as e:
            await self._fail_safely(job_id, "invalid_input", e.detail)
        except Exception as e:  # noqa: BLE001 - a bug must fail the job, not the server
            log.exception("localization of job %s failed", job_id)
            await self._fail_safely(job_id, "editor_error", f"localization failed unexpectedly: {type(e).__name__}: {e}")
        finally:
            if self._tasks.get(job_id) is asyncio.current_task():
                self._tasks.pop(job_id, None)

    async def _fail_safely(self, job_id: str, status: str, message: str) -> None:
        async with self._lock(job_id):
            job = await self.store.call("get_job", job_id)
            if job is not None and allowed(job["state"], "fail"):
                await self._move(job, "fail", message, {"status": status, "message": message})

    # ------------------------------------------------------------------ planning
    async def _plan_locked(self, job: dict[str, Any], *, pixel=None, localization: LocalizationResult | None = None,
                           source: str, event: str, localize_ms: float | None = None,
                           made_by: dict[str, Any] | None = None) -> dict[str, Any]:
        """Run ground .. plan, store the new revision, move the job (caller holds the job's lock)."""
        job_id = job["id"]
        task = await self._cpu_call(self.scenes.task, job["scene_id"])
        cfg = self._place_config(job.get("options") or {})
        start = self.vehicle.gripper_world()
        loop = asyncio.get_running_loop()

        def on_stage(stage: str, ms: float) -> None:
            if stage != "localize":
                loop.call_soon_threadsafe(self.hub.publish, job_id,
                                          {"id": None, "kind": "stage", "data": {"stage": stage, "state": "done", "ms": round(ms, 2)}})

        revision = int(job["revision"]) + 1
        rd = self.job_dir(job_id) / f"rev-{revision}"

        def run():  # everything CPU-bound here, off the event loop (the plan's JSON included)
            sm = self.scenes.scene_model(job["scene_id"], cfg.scene)
            og = self.scenes.object_geometry(job["scene_id"], cfg.object)
            result = place(task.scene, task.object, pixel=pixel, localization=localization, config=cfg,
                           scene_model=sm, start_p_world=start, on_stage=on_stage, object_geom=og)
            doc = result.to_json()
            if localize_ms is not None:
                doc["timings_ms"]["localize"] = round(localize_ms, 1)
            if localization is not None and localization.evidence.get("detection") is not None:
                doc["detection"] = localization.evidence["detection"]
            doc["source"] = source
            doc["made_by"] = made_by or {"via": "localizer", "session": None}
            if task.p_gt_world is not None and result.p_star_world is not None:
                doc["pe_cm"] = round(float(np.linalg.norm(result.p_star_world - task.p_gt_world) * 100), 3)
            self._write_revision_files(rd, result, doc, task)
            return result, doc

        try:
            result, doc = await self._cpu_call(run)
        except InputError as e:
            raise ApiError(422, "invalid_input", str(e), field=e.field) from None
        await self.store.call("add_revision", job_id, revision, source, doc)
        stages = {s: {"state": "done", "ms": round(doc["timings_ms"][s], 2)} for s in STAGES if s in doc["timings_ms"]}
        if result.stage is not None:
            stages[result.stage] = {"state": "failed", "ms": round(doc["timings_ms"].get(result.stage, 0.0), 2)}
        summary = {"status": doc["status"], "message": doc["message"], "stage": doc["stage"], "pixel": doc["pixel"],
                   "p_init_world": doc["p_init_world"], "p_star_world": doc["p_star_world"], "stages": stages,
                   "localization": doc.get("localization"), "result": doc}
        by = doc["made_by"]
        who = by["via"] + (f" session {by['session']}" if by.get("session") else "")
        job = await self._move(job, event, f"revision {revision} from {source} ({who})", summary, revision=revision)
        await self.emit(job_id, "revision", {"revision": revision, "source": source, "made_by": by, "status": doc["status"],
                                             "message": doc["message"], "pixel": doc["pixel"]})
        if self.view is not None:
            self.view.job_planned(job, result)
        if result.ok:
            job = await self._move(job, "present", "plan ready: waiting for the operator's confirm")
        else:
            job = await self._move(job, "fail", doc["message"])
        return job

    def _write_revision_files(self, rd: Path, result, doc: dict[str, Any], task) -> None:
        rd.mkdir(parents=True, exist_ok=True)
        (rd / "plan.json").write_text(json.dumps(doc))
        if doc.get("trajectory"):
            (rd / "trajectory.csv").write_text(artefacts.trajectory_csv(doc["trajectory"]))
        og = result.object
        if og is not None and result.p_star_world is not None:
            p = og.p_world + og.translation_to(result.p_star_world)
            (rd / "object_at_p_star.ply").write_bytes(artefacts.ply_bytes(p))
        if og is not None and result.p_init_world is not None:
            p = og.p_world + og.translation_to(result.p_init_world)
            (rd / "object_at_x_init.ply").write_bytes(artefacts.ply_bytes(p))

    # ------------------------------------------------------------------ operator actions
    async def override(self, job_id: str, pixel, via: str = "api", session: str | None = None) -> dict[str, Any]:
        """Plan again from `pixel`; `via` (page, 3d, api) and the 3D view's `session` are recorded
        with the new revision."""
        async with self._lock(job_id):
            job = await self.get(job_id)
            if allowed(job["state"], "override") is None:
                raise ApiError(409, "conflict", f"cannot override a job that is {job['state']}: "
                                                + ("create a new job to place again" if job["state"] in (S.EXECUTING, S.DONE, S.ABORTED)
                                                   else "wait for the current step"), state=job["state"])
            task = await self._cpu_call(self.scenes.task, job["scene_id"])
            from pipeline.localize.click import validate_pixel
            try:
                px = validate_pixel(pixel, task.scene.width, task.scene.height)
            except InputError as e:
                raise ApiError(422, "invalid_input", str(e), field="pixel") from None
            t = self._tasks.pop(job_id, None)
            if t is not None:
                t.cancel()  # the model call is cancelled, not awaited to completion
                await asyncio.gather(t, return_exceptions=True)
                job = await self.get(job_id)
            await self.emit(job_id, "stage", {"stage": "localize", "state": "done", "ms": 0.0, "status": "ok",
                                              "backend": "click"})
            return await self._plan_locked(job, pixel=px, source="click", event="override",
                                           made_by={"via": via, "session": session})

    async def confirm(self, job_id: str, plan_revision: int) -> tuple[dict[str, Any], bool]:
        """Returns (job, started). A second confirm of the same revision returns the same execution."""
        from pipeline.trajectory import Trajectory
        from vehicle.safety import VehicleError
        async with self._lock(job_id):
            job = await self.get(job_id)
            ex = job.get("execution")
            if ex is not None and ex.get("revision") == plan_revision:
                return job, False  # idempotent: it was confirmed already; nothing is flown twice
            if job["state"] != S.AWAITING_CONFIRMATION:
                raise ApiError(409, "conflict", f"cannot confirm a job that is {job['state']}", state=job["state"])
            if plan_revision != job["revision"]:
                raise ApiError(409, "stale_revision", f"plan revision {plan_revision} is not the current one "
                                                      f"({job['revision']}): reload the job and confirm what you see",
                               state=job["state"])
            try:
                traj = Trajectory.from_plan_json(job["result"])
            except InputError as e:
                raise ApiError(409, "conflict", f"the stored plan cannot be flown: {e}", state=job["state"]) from None
            try:
                self.vehicle.check_plan(traj)
            except VehicleError as e:
                raise ApiError(409, "plan_refused", f"the vehicle layer refuses this plan before arming: {e.message}",
                               state=job["state"]) from None
            self.vehicle.reserve(job_id)
            try:
                execution = {"id": uuid.uuid4().hex[:12], "revision": plan_revision, "confirmed_at": time.time(),
                             "vehicle_url": self.vehicle.url, "result": None, "outcome": None}
                job = await self._move(job, "confirm", f"revision {plan_revision} confirmed", {"execution": execution,
                                                                                                  "message": "flying"})
            except BaseException:
                self.vehicle.release_hold(job_id)
                raise
            self._flights[job_id] = {"t0": None, "flown": [], "t_release": None, "plan_t0_wall": None}
            self._tasks[job_id] = asyncio.create_task(self._fly(job_id, traj))
            return job, True

    async def abort(self, job_id: str, reason: str = "operator abort") -> dict[str, Any]:
        async with self._lock(job_id):
            job = await self.get(job_id)
            if job["state"] == S.EXECUTING:
                self.vehicle.abort(reason)
                await self.emit(job_id, "abort_requested", {"reason": reason, "action": self.vehicle.abort_action})
                return job
            if job["state"] == S.LOCALIZING:
                t = self._tasks.pop(job_id, None)
                if t is not None:
                    t.cancel()  # cancels the HTTP call to the model
                    await asyncio.gather(t, return_exceptions=True)
                job = await self.get(job_id)
            if allowed(job["state"], "abort") is None:
                raise ApiError(409, "conflict", f"cannot abort a job that is {job['state']}", state=job["state"])
            return await self._move(job, "abort", reason, {"message": f"aborted: {reason}", "status": job.get("status")})

    # ------------------------------------------------------------------ flight
    def _on_vehicle_event(self, d: dict[str, Any]) -> None:
        """Telemetry from the vehicle (on the loop): forwarded to the holding job's stream."""
        job_id = self.vehicle.holder_job_id
        if job_id is None:
            return
        fl = self._flights.get(job_id)
        if fl is not None:
            if d["kind"] == "phase" and d.get("phase") in ("transit", "approach", "takeoff") and fl["t0"] is None:
                fl["t0"] = d["t_s"]
            if d["kind"] == "position" and fl["t0"] is not None:
                fl["flown"].append([round(d["t_s"] - fl["t0"], 3), *d["p_gripper_world"]])
            if d["kind"] == "release" and fl["t0"] is not None:
                fl["t_release"] = d["t_s"] - fl["t0"]
        if d["kind"] in PERSISTED_KINDS:
            asyncio.ensure_future(self.emit(job_id, "vehicle", d))
        else:
            self.hub.publish(job_id, {"id": None, "kind": "vehicle", "data": d})
        if self.view is not None and d["kind"] == "position":
            self.view.vehicle_moved(d["p_body_world"], d["p_gripper_world"])

    async def _fly(self, job_id: str, traj) -> None:
        status, message, res_json = "failed", "", None
        try:
            if self.view is not None:
                self.view.flight_started(job_id)
            res = await self.vehicle.execute(traj)
            res_json = res.to_json()
            status, message = res_json["status"], res_json["message"]
        except asyncio.CancelledError:
            self.vehicle.abort("console shutting down")
            raise
        except Exception as e:  # noqa: BLE001
            log.exception("flight of job %s failed", job_id)
            message = f"execution failed unexpectedly: {type(e).__name__}: {e}"
        finally:
            self.vehicle.release_hold(job_id)
        async with self._lock(job_id):
            job = await self.get(job_id)
            fl = self._flights.pop(job_id, {"flown": [], "t_release": None})
            outcome = await self._cpu_call(self._outcome, job, res_json, fl)
            execution = {**(job.get("execution") or {}), "result": res_json, "outcome": outcome, "finished_at": time.time()}
            event = EXECUTION_FINAL.get(status, "fail")
            await self._move(job, event, message, {"execution": execution, "message": message,
                                                   "status": "ok" if status == "done" else status})
        if self._tasks.get(job_id) is asyncio.current_task():
            self._tasks.pop(job_id, None)

    def _outcome(self, job: dict[str, Any], res: dict | None, fl: dict[str, Any]) -> dict[str, Any]:
        out: dict[str, Any] = {"release_error_m": None, "release_p_world": None, "rest_p_world": None,
                               "rest_error_m": None, "simulated": self.simulated_drop}
        d = self.job_dir(job["id"])
        plan = job.get("result") or {}
        if fl.get("flown"):
            (d / "flight.json").write_text(json.dumps({"t_release_s": fl.get("t_release"), "flown": fl["flown"]}))
            (d / "height.svg").write_text(artefacts.height_plot_svg(plan.get("trajectory") or [],
                                                                    [[x[0], x[3]] for x in fl["flown"]],
                                                                    plan.get("t_release_s"), fl.get("t_release")))
            out["height_plot"] = f"/api/v1/jobs/{job['id']}/artefacts/height.svg"
        if res is None:
            return out
        out["release_error_m"] = res.get("release_error_m")
        out["release_p_world"] = res.get("release_p_world")
        if self.simulated_drop and res.get("release_p_world") is not None:
            # where the simulated vehicle's drop model puts the object: the same GroundModel the
            # sim-vehicle uses, on this job's scene
            from vehicle.sim.outcome import GroundModel, drop
            task = self.scenes.task(job["scene_id"])
            og = (plan.get("object") or {})
            grasp = (plan.get("plan") or {}).get("grasp_offset_m", og.get("height_m", 0.0)) or 0.0
            p_rel = np.asarray(res["release_p_world"], float) - np.array([0.0, 0.0, grasp])
            rest = drop(GroundModel.from_frame(task.scene), p_rel)
            out["rest_p_world"] = _r(rest, 4)
            if plan.get("p_star_world") is not None:
                out["rest_error_m"] = round(float(np.linalg.norm(rest - np.asarray(plan["p_star_world"]))), 4)
        return out

    # ------------------------------------------------------------------ restart + replay
    async def recover(self) -> list[str]:
        """At start, before serving: whatever was in flight when the server died is interrupted,
        said so in its history, and never resumed."""
        stuck = await self.store.call("jobs_in_states", [str(s) for s in ACTIVE_STATES])
        out = []
        for job in stuck:
            was = job["state"]
            detail = (f"the console stopped while this job was {was}; nothing was resumed"
                      + ("; the vehicle was not commanded again - check it, then re-plan and confirm to fly"
                         if was == S.EXECUTING else "; override with a click or create the job again"))
            ex = job.get("execution")
            upd = {"message": detail, "status": "interrupted"}
            if ex is not None and ex.get("result") is None:
                upd["execution"] = {**ex, "result": {"status": "interrupted", "message": detail}}
            await self._move(job, "interrupt", detail, upd)
            out.append(job["id"])
        return out

    async def replay(self, job_id: str) -> tuple[dict[str, Any], bool]:
        """A new job that re-runs this job's stored localization through today's pipeline: the
        stored edited image through the marker detector, or the stored pixel."""
        job = await self.get(job_id)
        if job.get("result") is None:
            raise ApiError(409, "conflict", "this job has no stored localization to replay", state=job["state"])
        new_req = {"scene_id": job["scene_id"], "instruction": job["instruction"], "options": job.get("options") or {},
                   "localizer": {"name": "click", "config": {}}, "replay_of": job_id}
        new, _ = await self.create(new_req)
        edited = self.jobs_dir / job_id / "edited.png"
        async with self._lock(new["id"]):
            new = await self.get(new["id"])
            if edited.is_file():
                from pipeline.localize.marker import detect_marker
                from pipeline.task import read_color
                task = await self._cpu_call(self.scenes.task, job["scene_id"])
                img = await self._cpu_call(read_color, edited, "edited")
                det = await self._cpu_call(detect_marker, task.scene.color, img)
                loc = LocalizationResult(det.pixel, det.status, "replay-of-" + job["localizer"]["name"], message=det.message,
                                         timings_ms=det.timings_ms, evidence={"detection": det.summary()})
                await self._cpu_call(artefacts.write_png, self.job_dir(new["id"]) / "edited.png", img)
                new = await self._plan_locked(new, localization=loc, source=f"replay of {job_id}", event="override",
                                               made_by={"via": "replay", "session": None})
            elif job.get("pixel") is not None:
                new = await self._plan_locked(new, pixel=job["pixel"], source=f"replay of {job_id}", event="override",
                                               made_by={"via": "replay", "session": None})
        return new, True

    async def shutdown(self) -> None:
        for jid, t in list(self._tasks.items()):
            t.cancel()
        await asyncio.gather(*self._tasks.values(), return_exceptions=True)
        if self._own_cpu:
            self._cpu.shutdown(wait=False, cancel_futures=True)
