"""The job engine: placement jobs moved through the lifecycle (server/lifecycle.py), no HTTP in it.

Every move is a compare-and-set in the store, recorded with its time; a new plan revision
(server/revisions.py) is stored before the job moves. Refusals are server/domain_errors.py.

Work placement: model calls are async on the loop (bounded by a semaphore); the CPU stages
(ground .. plan) run on a small thread pool; the scene model is built once per scene
(SceneLibrary caches it), so an override costs ground + object + refine + plan only.
"""
from __future__ import annotations

import asyncio
import logging
import time
import uuid
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import InputError
from pipeline.localize.base import LocalizationResult

from . import artefacts, flights, revisions, verify
from .domain_errors import (Conflict, DomainError, IdempotencyMismatch, InvalidInput, NotFound, PlanRefused,
                            StaleRevision)
from .hub import EventHub
from .lifecycle import ACTIVE_STATES, DURABLE_EVENTS, EXECUTION_FINAL, JobState, allowed, allowed_actions, is_terminal
from .localizer_factory import LocalizerFactory
from .moves import is_move
from .revisions import RevisionRequest
from .scenes import SceneLibrary
from .store import AsyncStore, Job, StaleState
from .vehicle_link import PERSISTED_KINDS, VehicleManager

log = logging.getLogger("aermani.console.jobs")
S = JobState
LIST_HINT = "list jobs with GET /api/v1/jobs"


def _check_job_id(job_id: str) -> None:
    if not isinstance(job_id, str) or not job_id or len(job_id) > 64:
        raise NotFound(f"no job {job_id!r}")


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
        self.localizers = LocalizerFactory(scenes, cpu_procs)
        self._tasks: dict[str, asyncio.Task] = {}
        self._locks: dict[str, asyncio.Lock] = {}
        self._flights: dict[str, flights.FlightRecord] = {}
        self.view = view            # the 3D view's bridge (server/view_bridge.py), or None
        self.simulated_drop = simulated_drop
        self.camera = None          # the console's camera (server/camera.py): plans come back to look, flights are verified
        vehicle.add_listener(self._on_vehicle_event)

    # ------------------------------------------------------------------ reads
    def _lock(self, job_id: str) -> asyncio.Lock:
        return self._locks.setdefault(job_id, asyncio.Lock())

    def job_dir(self, job_id: str) -> Path:
        d = self.jobs_dir / job_id
        d.mkdir(parents=True, exist_ok=True)
        return d

    async def _cpu_call(self, fn, *args, **kw):
        return await asyncio.get_running_loop().run_in_executor(self._cpu, lambda: fn(*args, **kw))

    async def get(self, job_id: str) -> Job:
        _check_job_id(job_id)
        job = await self.store.get_job(job_id)
        if job is None:
            raise NotFound(f"no job {job_id!r}: {LIST_HINT}")
        return job

    async def job_view(self, job_id: str) -> tuple[Job, list[dict[str, Any]], list[dict[str, Any]]]:
        """The job, its transitions and its revisions' summaries, read in one store call."""
        _check_job_id(job_id)
        job, history, revs = await self.store.job_view(job_id)
        if job is None:
            raise NotFound(f"no job {job_id!r}: {LIST_HINT}")
        return job, history, revs

    async def list(self, states: list[str] | None, limit: int, offset: int) -> tuple[list[Job], int]:
        return await self.store.list_jobs(states, limit, offset)

    async def revision(self, job_id: str, revision: int) -> dict[str, Any]:
        await self.get(job_id)
        rev = await self.stored_revision(job_id, revision) if 0 <= revision < 10**9 else None
        if rev is None:
            raise NotFound(f"job {job_id} has no revision {revision}")
        return rev

    async def stored_revision(self, job_id: str, revision: int) -> dict[str, Any] | None:
        return await self.store.get_revision(job_id, revision)

    async def events_after(self, job_id: str, after_id: int) -> list[dict[str, Any]]:
        return await self.store.events_after(job_id, after_id)

    def public(self, job: Job) -> dict[str, Any]:
        """The job as the API returns it (never a key or token; arrays already JSON)."""
        out = dict(job)
        out["url"] = f"/api/v1/jobs/{job['id']}"
        out["terminal"] = is_terminal(job["state"])
        out["allowed_actions"] = allowed_actions(job["state"])
        return out

    # ------------------------------------------------------------------ moves
    async def emit(self, job_id: str, kind: str, data: dict[str, Any], persist: bool = True) -> None:
        ev_id = await self.store.add_event(job_id, kind, data) if persist else None
        self.hub.publish(job_id, {"id": ev_id, "kind": kind, "data": data})

    async def _move(self, job: Job, event: str, detail: str = "", updates: dict | None = None,
                    revision: int | None = None) -> Job:
        to = allowed(job["state"], event)
        if to is None:
            raise Conflict(f"cannot {event} a job that is {job['state']}", state=job["state"])
        try:
            new = await self.store.transition(job["id"], job["state"], str(to), event, detail, updates or {}, revision,
                                              event in DURABLE_EVENTS)
        except StaleState as e:
            raise Conflict(f"the job moved to {e.current} meanwhile; reload it", state=e.current) from None
        await self.emit(job["id"], "state", {"from": job["state"], "to": str(to), "event": event, "detail": detail,
                                             "job": self.public(new)})
        return new

    # ------------------------------------------------------------------ create
    async def _validate_request(self, req: dict[str, Any]) -> tuple[str, dict[str, Any], Any, str]:
        """(localizer name, its config, the click's pixel or None, the instruction), or InvalidInput."""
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
                raise InvalidInput(str(e), field=e.field) from None
        self.localizers.get(name, config, scene_id)
        instruction = (req.get("instruction") or task.instruction or "").strip()
        if not instruction:
            raise InvalidInput("give an instruction (the scene has none stored)", field="instruction")
        return name, config, pixel, instruction

    async def _store_new(self, job: Job, idempotency_key: str | None) -> tuple[Job, bool]:
        try:
            return await self.store.create_job(job, idempotency_key), True
        except Exception as e:  # noqa: BLE001 - UNIQUE race on the key: the other request wins
            if idempotency_key and "UNIQUE" in str(e):
                old = await self.store.get_job_by_key(idempotency_key)
                if old is not None:
                    return old, False
            raise

    async def create(self, req: dict[str, Any], idempotency_key: str | None = None) -> tuple[Job, bool]:
        """Returns (job, created). Validation errors are raised before anything is stored."""
        if idempotency_key:
            old = await self.store.get_job_by_key(idempotency_key)
            if old is not None:
                if old.get("request") != req:
                    raise IdempotencyMismatch("this Idempotency-Key was used with a different request",
                                              field="Idempotency-Key")
                return old, False
        name, config, pixel, instruction = await self._validate_request(req)
        job = {"id": uuid.uuid4().hex[:12], "state": str(S.CREATED), "scene_id": req["scene_id"],
               "instruction": instruction, "localizer": {"name": name, "config": config},
               "options": req.get("options") or {}, "request": req, "status": None, "message": "created",
               "stage": None, "stages": {}, "pixel": None, "p_init_world": None, "p_star_world": None,
               "localization": None, "result": None, "execution": None, "replay_of": req.get("replay_of")}
        job, created = await self._store_new(job, idempotency_key)
        if not created:
            return job, False
        await self.emit(job["id"], "state", {"from": None, "to": job["state"], "event": "create", "detail": "",
                                             "job": self.public(job)})
        if name == "click" and pixel is None:
            job = await self.store.update_doc(job["id"], {"message": "waiting for a click on the scene image "
                                                                     "(Click mode: the click is the localization)"})
        else:
            job = await self._move(job, "localize", f"{name} localizer")
            self._tasks[job["id"]] = asyncio.create_task(self._localize(job["id"]))
        return job, True

    # ------------------------------------------------------------------ localization
    async def _store_edit(self, job_id: str, res: LocalizationResult) -> None:
        edited, png = res.evidence.get("edited_image"), res.evidence.get("edited_png")
        if isinstance(png, bytes):  # the provider's own PNG is the edit as detected: stored as it came
            await self._cpu_call(artefacts.write_bytes, self.job_dir(job_id) / "edited.png", png)
        elif isinstance(edited, np.ndarray):
            await self._cpu_call(artefacts.write_png, self.job_dir(job_id) / "edited.png", edited)

    async def _localize(self, job_id: str) -> None:
        try:
            job = await self.get(job_id)
            task = await self._cpu_call(self.scenes.task, job["scene_id"])
            name, config = job["localizer"]["name"], dict(job["localizer"]["config"])
            loc = self.localizers.get(name, config, job["scene_id"])
            ctx: dict[str, Any] = {"task_id": "edited" if name == "replay" else job["scene_id"]}
            if name == "click":
                ctx["pixel"] = config.get("pixel")
            await self.emit(job_id, "stage", {"stage": "localize", "state": "running", "backend": name})
            t0 = time.perf_counter()
            async with self._model_sem:
                res: LocalizationResult = await loc.localize(task.scene.color, job["instruction"], **ctx)
            ms = (time.perf_counter() - t0) * 1e3
            await self._store_edit(job_id, res)
            async with self._lock(job_id):
                job = await self.get(job_id)
                if job["state"] != S.LOCALIZING:
                    return  # overridden or aborted meanwhile: the click or the abort won
                await self.emit(job_id, "stage", {"stage": "localize", "state": "done" if res.ok else "failed",
                                                  "ms": round(ms, 1), "status": str(res.status)})
                await self._plan_locked(job, RevisionRequest(name, localization=res, localize_ms=ms), "localized")
        except asyncio.CancelledError:
            raise
        except DomainError as e:
            await self._fail_safely(job_id, "invalid_input", e.detail)
        except Exception as e:  # noqa: BLE001 - a bug must fail the job, not the server
            log.exception("localization of job %s failed", job_id)
            await self._fail_safely(job_id, "editor_error", f"localization failed unexpectedly: {type(e).__name__}: {e}")
        finally:
            if self._tasks.get(job_id) is asyncio.current_task():
                self._tasks.pop(job_id, None)

    async def _fail_safely(self, job_id: str, status: str, message: str) -> None:
        async with self._lock(job_id):
            job = await self.store.get_job(job_id)
            if job is not None and allowed(job["state"], "fail"):
                await self._move(job, "fail", message, {"status": status, "message": message})

    # ------------------------------------------------------------------ planning
    async def _plan_locked(self, job: Job, req: RevisionRequest, event: str) -> Job:
        """Run ground .. plan, store the new revision, move the job (the caller holds the job's lock)."""
        job_id = job["id"]
        loop = asyncio.get_running_loop()

        def on_stage(stage: str, ms: float) -> None:
            if stage != "localize":
                loop.call_soon_threadsafe(self.hub.publish, job_id, {"id": None, "kind": "stage", "data": {
                    "stage": stage, "state": "done", "ms": round(ms, 2)}})

        revision = int(job["revision"]) + 1
        req.instruction = job.get("instruction")   # it may say how to turn the object
        try:
            result, doc = await self._cpu_call(
                revisions.make_revision, self.scenes, job["scene_id"], self._plan_options(job), req,
                self._plan_start(job), self.job_dir(job_id) / f"rev-{revision}", on_stage)
        except InputError as e:
            raise InvalidInput(str(e), field=e.field) from None
        await self.store.add_revision(job_id, revision, req.source, doc)
        job = await self._move(job, event, f"revision {revision} from {req.source} ({req.who})",
                               revisions.job_fields(result, doc), revision=revision)
        await self.emit(job_id, "revision", revisions.revision_event(revision, req, doc))
        if self.view is not None:
            self.view.job_planned(job, result)
        if result.ok:
            return await self._move(job, "present", "plan ready: waiting for the operator's confirm")
        return await self._move(job, "fail", doc["message"])

    def _plan_start(self, job: Job):
        """Where the vehicle is; for a capture flown back to, where it was taken: each flight then
        starts and ends at that viewpoint (the executor bridges a few cm) and does not drift by the
        few cm the executor's release trim leaves at the end of every flight."""
        start = self.vehicle.plan_start_world()
        if start is None or not self._plan_options(job)["return_to_viewpoint"]:
            return start
        T_wb = self.scenes.info(job["scene_id"]).get("T_world_body")
        ex = self.vehicle.executor
        if T_wb is None or ex is None:
            return start
        return np.asarray(T_wb, float)[:3, 3] + np.asarray(ex.cfg.p_body_gripper, float)

    def _plan_options(self, job: Job) -> dict[str, Any]:
        opts = dict(job.get("options") or {})
        if opts.get("return_to_viewpoint") is None:   # a capture: come back to where it was taken and look
            opts["return_to_viewpoint"] = (self.camera is not None and self.camera.configured
                                           and self.scenes.info(job["scene_id"]).get("source") == "capture")
        return opts

    # ------------------------------------------------------------------ operator actions
    async def _cancel_work(self, job_id: str) -> bool:
        """Cancel the job's model call in flight (cancelled, not awaited to completion)."""
        t = self._tasks.pop(job_id, None)
        if t is None:
            return False
        t.cancel()
        await asyncio.gather(t, return_exceptions=True)
        return True

    async def override(self, job_id: str, pixel, via: str = "api", session: str | None = None,
                       yaw_deg: float | None = None) -> Job:
        """Plan again from `pixel` (None: the current revision's) at `yaw_deg` (None: refinement
        chooses); `via` (page, 3d, api) and the 3D view's `session` are recorded with the new revision."""
        async with self._lock(job_id):
            job = await self.get(job_id)
            if allowed(job["state"], "override") is None:
                hint = ("create a new job to place again" if job["state"] in (S.EXECUTING, S.DONE, S.ABORTED)
                        else "wait for the current step")
                raise Conflict(f"cannot override a job that is {job['state']}: {hint}", state=job["state"])
            task = await self._cpu_call(self.scenes.task, job["scene_id"])
            from pipeline.localize.click import validate_pixel
            if pixel is None:   # a yaw alone: the point the shown revision planned from
                if not job.get("pixel"):
                    raise InvalidInput("no point to turn the object at yet: give a pixel with the yaw", field="pixel")
                pixel = job["pixel"]
            try:
                px = validate_pixel(pixel, task.scene.width, task.scene.height)
            except InputError as e:
                raise InvalidInput(str(e), field="pixel") from None
            if await self._cancel_work(job_id):
                job = await self.get(job_id)
            await self.emit(job_id, "stage", {"stage": "localize", "state": "done", "ms": 0.0, "status": "ok",
                                              "backend": "click"})
            req = RevisionRequest("click" if yaw_deg is None else "click and yaw", pixel=px,
                                  made_by={"via": via, "session": session}, yaw_deg=yaw_deg)
            return await self._plan_locked(job, req, "override")

    def _flyable(self, job: Job, plan_revision: int):
        """The stored plan as a Trajectory the vehicle layer accepts, or the 409 that says why not."""
        from pipeline.trajectory import Trajectory
        from vehicle.safety import VehicleError
        if job["state"] != S.AWAITING_CONFIRMATION:
            raise Conflict(f"cannot confirm a job that is {job['state']}", state=job["state"])
        if plan_revision != job["revision"]:
            raise StaleRevision(f"plan revision {plan_revision} is not the current one ({job['revision']}): "
                                "reload the job and confirm what you see", state=job["state"])
        try:
            traj = Trajectory.from_plan_json(job["result"])
        except InputError as e:
            raise Conflict(f"the stored plan cannot be flown: {e}", state=job["state"]) from None
        try:
            self.vehicle.check_plan(traj)
        except VehicleError as e:
            raise PlanRefused(f"the vehicle layer refuses this plan before arming: {e.message}",
                              state=job["state"]) from None
        return traj

    async def confirm(self, job_id: str, plan_revision: int) -> tuple[Job, bool]:
        """Returns (job, started). A second confirm of the same revision returns the same execution."""
        async with self._lock(job_id):
            job = await self.get(job_id)
            ex = job.get("execution")
            if ex is not None and ex.get("revision") == plan_revision:
                return job, False  # idempotent: it was confirmed already; nothing is flown twice
            traj = self._flyable(job, plan_revision)
            self.vehicle.reserve(job_id)
            try:
                execution = {"id": uuid.uuid4().hex[:12], "revision": plan_revision, "confirmed_at": time.time(),
                             "vehicle_url": self.vehicle.url, "result": None, "outcome": None}
                job = await self._move(job, "confirm", f"revision {plan_revision} confirmed",
                                       {"execution": execution, "message": "flying"})
            except BaseException:
                self.vehicle.release_hold(job_id)
                raise
            self._flights[job_id] = flights.FlightRecord()
            self._tasks[job_id] = asyncio.create_task(self._fly(job_id, traj))
            return job, True

    async def abort(self, job_id: str, reason: str = "operator abort") -> Job:
        async with self._lock(job_id):
            job = await self.get(job_id)
            if job["state"] == S.EXECUTING:
                self.vehicle.abort(reason)
                await self.emit(job_id, "abort_requested", {"reason": reason, "action": self.vehicle.abort_action})
                return job
            if job["state"] == S.LOCALIZING:
                await self._cancel_work(job_id)   # cancels the HTTP call to the model
                job = await self.get(job_id)
            if allowed(job["state"], "abort") is None:
                raise Conflict(f"cannot abort a job that is {job['state']}", state=job["state"])
            return await self._move(job, "abort", reason, {"message": f"aborted: {reason}", "status": job.get("status")})

    # ------------------------------------------------------------------ flight
    def _on_vehicle_event(self, d: dict[str, Any]) -> None:
        """Telemetry from the vehicle (on the loop): forwarded to the holding job's stream."""
        job_id = self.vehicle.holder_job_id
        if job_id is None or is_move(job_id):   # a move to a viewpoint is no job's flight
            return
        record = self._flights.get(job_id)
        if record is not None:
            record.on_event(d)
        if d["kind"] in PERSISTED_KINDS:
            asyncio.ensure_future(self.emit(job_id, "vehicle", d))
        else:
            self.hub.publish(job_id, {"id": None, "kind": "vehicle", "data": d})
        if self.view is not None and d["kind"] == "position":
            self.view.vehicle_moved(d["p_body_world"], d["p_gripper_world"])

    async def _fly(self, job_id: str, traj) -> None:
        status, message, res_json, before, checked = "failed", "", None, None, None
        try:
            if self.view is not None:
                self.view.flight_started(job_id)
            before = await verify.before_flight(self.camera, await self.get(job_id), self.job_dir(job_id))
            res = await self.vehicle.execute(traj)
            res_json = res.to_json()
            status, message = res_json["status"], res_json["message"]
            if status == "done":   # looked at while the job still holds the vehicle: nothing else moves it
                checked = await verify.after_flight(self.camera, self.scenes, await self.get(job_id), before,
                                                    self.job_dir(job_id))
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
            record = self._flights.pop(job_id, None) or flights.FlightRecord()
            out = await self._cpu_call(flights.outcome, job, res_json, record, self.job_dir(job_id), self.scenes,
                                       self.simulated_drop)
            execution = {**(job.get("execution") or {}), "result": res_json, "outcome": out, "finished_at": time.time(),
                         "verification": checked}
            if checked is not None:
                await self.emit(job_id, "verification", checked)
                if self.view is not None:
                    self.view.verified(job_id, checked)
            await self._move(job, EXECUTION_FINAL.get(status, "fail"), message, {
                "execution": execution, "message": message, "status": "ok" if status == "done" else status})
        if status == "done" and self.vehicle.is_simulated:
            await self.vehicle.load_next_object()
        if self._tasks.get(job_id) is asyncio.current_task():
            self._tasks.pop(job_id, None)

    # ------------------------------------------------------------------ restart + replay
    async def recover(self) -> list[str]:
        """At start, before serving: whatever was in flight when the server died is interrupted,
        said so in its history, and never resumed."""
        stuck = await self.store.jobs_in_states([str(s) for s in ACTIVE_STATES])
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

    async def _replayed_localization(self, job: Job, new_id: str) -> LocalizationResult:
        """The old job's stored edit through today's marker detector (stored with the new job too)."""
        from pipeline.localize.marker import detect_marker
        from pipeline.task import read_color
        task = await self._cpu_call(self.scenes.task, job["scene_id"])
        img = await self._cpu_call(read_color, self.jobs_dir / job["id"] / "edited.png", "edited")
        det = await self._cpu_call(detect_marker, task.scene.color, img)
        await self._cpu_call(artefacts.write_png, self.job_dir(new_id) / "edited.png", img)
        return LocalizationResult(det.pixel, det.status, "replay-of-" + job["localizer"]["name"], message=det.message,
                                  timings_ms=det.timings_ms, evidence={"detection": det.summary()})

    async def replay(self, job_id: str) -> tuple[Job, bool]:
        """A new job that re-runs this job's stored localization through today's pipeline: the
        stored edited image through the marker detector, or the stored pixel."""
        job = await self.get(job_id)
        if job.get("result") is None:
            raise Conflict("this job has no stored localization to replay", state=job["state"])
        new_req = {"scene_id": job["scene_id"], "instruction": job["instruction"], "options": job.get("options") or {},
                   "localizer": {"name": "click", "config": {}}, "replay_of": job_id}
        new, _ = await self.create(new_req)
        by = {"via": "replay", "session": None}
        async with self._lock(new["id"]):
            new = await self.get(new["id"])
            if (self.jobs_dir / job_id / "edited.png").is_file():
                loc = await self._replayed_localization(job, new["id"])
                new = await self._plan_locked(new, RevisionRequest(f"replay of {job_id}", localization=loc, made_by=by),
                                              "override")
            elif job.get("pixel") is not None:   # with the operator's yaw when one was set
                rf = (job["result"] or {}).get("refinement") or {}
                yaw = rf.get("yaw_deg") if rf.get("yaw_reason") == "operator" else None
                new = await self._plan_locked(new, RevisionRequest(f"replay of {job_id}", pixel=job["pixel"], made_by=by,
                                                                   yaw_deg=yaw), "override")
        return new, True

    async def shutdown(self) -> None:
        for t in list(self._tasks.values()):
            t.cancel()
        await asyncio.gather(*self._tasks.values(), return_exceptions=True)
        if self._own_cpu:
            self._cpu.shutdown(wait=False, cancel_futures=True)
