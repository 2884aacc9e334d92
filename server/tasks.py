"""Multi-step tasks: an ordered list of placements run one after the other, each as an ordinary
placement job (so each waits for its own confirm in the page, and nothing here can fly a step
without one). A step uses its scene, or captures one when it has none (the camera's capture,
when this console has it); it localizes, plans, waits for the operator, flies, and is verified
where the console can verify, before the next step starts. The first step that does not end
`done` stops the task and is named (`failed_step`); the steps after it are `skipped`.

Persisted as one document per task (server/store.py, `tasks`). A restart resumes nothing: a
running task and its running step become `interrupted`, as their job does."""
from __future__ import annotations

import asyncio
import logging
import time
import uuid
from typing import Any

from .domain_errors import Conflict, DomainError, NotFound
from .hub import EventHub
from .store import AsyncStore

log = logging.getLogger("aermani.console.tasks")
JOB_ENDS = {"done", "failed", "aborted", "interrupted"}
POLL_S = 0.25
NO_CAPTURE = ("capture not available: this console has no camera to capture a scene with (its vehicle profile "
              "names none); give the step a scene_id")


class TaskRunner:
    def __init__(self, store: AsyncStore, engine, hub: EventHub, capture=None):
        """capture(label) -> scene_id (awaitable): the camera's, when the console has one. The
        verification is the flight's own (execution.verification, where the console checks by looking)."""
        self.store, self.engine, self.hub = store, engine, hub
        self.capture = capture
        self._runs: dict[str, asyncio.Task] = {}

    @staticmethod
    def public(task: dict[str, Any]) -> dict[str, Any]:
        return {**task, "url": f"/api/v1/tasks/{task['id']}"}

    async def get(self, task_id: str) -> dict[str, Any]:
        task = await self.store.get_task(task_id) if isinstance(task_id, str) and len(task_id) <= 64 else None
        if task is None:
            raise NotFound(f"no task {task_id!r}: list tasks with GET /api/v1/tasks")
        return task

    async def list(self, limit: int, offset: int) -> tuple[list[dict[str, Any]], int]:
        return await self.store.list_tasks(limit, offset)

    async def create(self, req: dict[str, Any]) -> dict[str, Any]:
        """Validate every step that names a scene (before anything runs), store the task, start it."""
        for i, st in enumerate(req["steps"]):
            if st.get("scene_id") is not None:
                try:
                    await self.engine._validate_request(self._job_request(st))
                except DomainError as e:
                    e.field = f"steps.{i}.{e.field or 'scene_id'}"
                    raise
        steps = [{"index": i, "instruction": st["instruction"], "object": st.get("object"), "scene_id": st.get("scene_id"),
                  "localizer": st["localizer"], "options": st.get("options") or {}, "state": "pending", "job_id": None,
                  "job_state": None, "message": None, "verification": None, "started_at": None, "finished_at": None}
                 for i, st in enumerate(req["steps"])]
        task = await self.store.create_task({"id": "t" + uuid.uuid4().hex[:11], "state": "running", "name": req.get("name"),
                                             "current_step": None, "failed_step": None,
                                             "message": f"{len(steps)} steps", "steps": steps})
        self._runs[task["id"]] = asyncio.create_task(self._run(task["id"]))
        return task

    async def abort(self, task_id: str, reason: str) -> dict[str, Any]:
        """Stop the task: its running step's job is aborted (through the engine: a flight holds)."""
        task = await self.get(task_id)
        if task["state"] != "running":
            raise Conflict(f"cannot abort a task that is {task['state']}", state=task["state"])
        i = task["current_step"]
        job_id = task["steps"][i]["job_id"] if i is not None else None
        if job_id is not None:
            try:
                await self.engine.abort(job_id, f"task aborted: {reason}")
            except Conflict:
                pass   # the job ended meanwhile: the runner records how
        else:
            run = self._runs.pop(task_id, None)
            if run is not None:
                run.cancel()
            task["state"], task["message"] = "aborted", f"aborted: {reason}"
            task = await self._save(task, durable=True)
        return task

    @staticmethod
    def _job_request(step: dict[str, Any]) -> dict[str, Any]:
        return {"scene_id": step["scene_id"], "instruction": step["instruction"], "localizer": step["localizer"],
                "options": {k: v for k, v in (step.get("options") or {}).items() if v is not None}}

    async def _save(self, task: dict[str, Any], durable: bool = False) -> dict[str, Any]:
        task = await self.store.save_task(task, durable)
        self.hub.publish("task:" + task["id"], {"id": None, "kind": "task", "data": self.public(task)})
        return task

    async def _run(self, task_id: str) -> None:
        try:
            task = await self.get(task_id)
            for i in range(len(task["steps"])):
                task["current_step"] = i
                task = await self._run_step(task, i)
                if task["steps"][i]["state"] != "done":
                    st = task["steps"][i]
                    for later in task["steps"][i + 1:]:
                        later["state"], later["message"] = "skipped", f"step {i + 1} did not complete"
                    task.update(state="aborted" if st["state"] == "aborted" else "failed", failed_step=i,
                                current_step=None, message=f"step {i + 1} of {len(task['steps'])} {st['state']}: {st['message']}")
                    await self._save(task, durable=True)
                    return
            task.update(state="done", current_step=None, message=f"all {len(task['steps'])} steps done")
            await self._save(task, durable=True)
        except asyncio.CancelledError:
            raise
        except Exception as e:  # noqa: BLE001 - a bug must stop the task, not the console
            log.exception("task %s failed", task_id)
            task = await self.store.get_task(task_id)
            if task is not None and task["state"] == "running":
                task.update(state="failed", message=f"the task runner failed unexpectedly: {type(e).__name__}: {e}")
                await self._save(task, durable=True)
        finally:
            self._runs.pop(task_id, None)

    async def _run_step(self, task: dict[str, Any], i: int) -> dict[str, Any]:
        st = task["steps"][i]
        st.update(state="running", started_at=time.time(), message="starting")
        task = await self._save(task)
        st = task["steps"][i]
        try:
            if st["scene_id"] is None:
                if self.capture is None:
                    raise Conflict(NO_CAPTURE)
                st["scene_id"] = await self.capture(f"task {task['id']} step {i + 1}")
            job, _ = await self.engine.create(self._job_request(st))
        except DomainError as e:
            st.update(state="failed", message=e.detail, finished_at=time.time())
            return await self._save(task)
        st.update(job_id=job["id"], job_state=job["state"], message="placing: confirm it in the console when planned")
        task = await self._save(task)
        job = await self._wait_job(task, i, job["id"])
        st = task["steps"][i]
        st.update(job_state=job["state"], finished_at=time.time(), message=job.get("message"))
        st["state"] = {"done": "done", "aborted": "aborted", "interrupted": "interrupted"}.get(job["state"], "failed")
        ver = (job.get("execution") or {}).get("verification")
        st["verification"] = ver
        if st["state"] == "done" and isinstance(ver, dict) and ver.get("checked") and ver.get("seen") is False:
            # flown, but looking afterwards did not find the object at P*: the next step would build on it
            st.update(state="failed", message=f"flown, but the check by looking failed: {ver.get('message')}")
        return await self._save(task)

    async def _wait_job(self, task: dict[str, Any], i: int, job_id: str) -> dict[str, Any]:
        """Until the step's job ends, recording its state as it goes (the page shows it)."""
        while True:
            job = await self.engine.get(job_id)
            if job["state"] in JOB_ENDS:
                return job
            if job["state"] != task["steps"][i]["job_state"]:
                task["steps"][i]["job_state"] = job["state"]
                task = await self._save(task)
            await asyncio.sleep(POLL_S)

    async def recover(self) -> list[str]:
        """At start: a task that was running is interrupted, with its running step; nothing resumes."""
        out = []
        for task in await self.store.tasks_in_states(["running"]):
            for st in task["steps"]:
                if st["state"] == "running":
                    st.update(state="interrupted", message="the console stopped during this step; nothing was resumed")
                elif st["state"] == "pending":
                    st.update(state="skipped", message="the task was interrupted before this step")
            task.update(state="interrupted", current_step=None,
                        message="the console stopped while this task ran; nothing was resumed (create it again)")
            await self.store.save_task(task, durable=True)
            out.append(task["id"])
        return out

    async def shutdown(self) -> None:
        for t in list(self._runs.values()):
            t.cancel()
        await asyncio.gather(*self._runs.values(), return_exceptions=True)
