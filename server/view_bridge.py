"""The bridge between the job engine and the 3D view: the engine's moments (a plan, a flight, a
position) drawn for the job the page shows, and clicks in the 3D view turned back into overrides
of that job, made by the view session that clicked."""
from __future__ import annotations

import asyncio
import logging
import threading
from typing import TYPE_CHECKING, Any

import numpy as np

from .domain_errors import DomainError
from .scenes import SceneLibrary

if TYPE_CHECKING:
    from .jobs import JobEngine
    from .view3d import View3D

log = logging.getLogger("aermani.console")


def _scene_cfg(task):
    """The scene model the jobs use for this scene (its sensor), so the view shares their cached one."""
    from pipeline.place import PlaceConfig, config_for_task
    return config_for_task(task, PlaceConfig()).scene


class ViewBridge:
    def __init__(self, engine: "JobEngine", scenes: SceneLibrary, view: "View3D"):
        self.engine, self.scenes, self.view = engine, scenes, view
        self.job_id: str | None = None
        self.shown: tuple[str, int] | None = None    # (job, revision) drawn now
        self._lock = threading.Lock()                  # the loop and the routes' threads both draw
        self._clicks: set[asyncio.Task] = set()

    def _drawn_already(self, job: dict[str, Any]) -> bool:
        return self.shown is not None and self.shown[0] == job["id"] and self.shown[1] >= job["revision"]

    def show_job(self, job: dict[str, Any]) -> None:
        """The page asks the view to show this job (any thread)."""
        from .view3d import PlanView
        with self._lock:
            if self._drawn_already(job):
                self.job_id = job["id"]
                return   # drawn already (when it was planned), or a newer revision is
            task = self.scenes.task(job["scene_id"])
            self.view.show_scene(job["scene_id"], task.scene, self.scenes.scene_model(job["scene_id"], _scene_cfg(task)))
            obj = None
            if job.get("result") and task.object is not None:
                from pipeline.objects import object_geometry
                obj = object_geometry(task.object).p_world
            pv = PlanView.from_json(job["id"], job["revision"], job["result"], obj) if job.get("result") else None
            self.view.show_plan(pv)
            ver = (job.get("execution") or {}).get("verification") or {}
            self.view.show_verification(ver.get("p_seen_world"), ver.get("message"))
            self.job_id, self.shown = job["id"], (job["id"], job["revision"])

    def job_planned(self, job: dict[str, Any], result) -> None:
        """A new plan revision (event loop): drawn at once, so the 3D view never lags the page;
        the view follows the job planned last (the page re-asserts its own with POST /view)."""
        from .view3d import PlanView
        with self._lock:
            if self._drawn_already(job):
                return
            try:
                task = self.scenes.task(job["scene_id"])
                self.view.show_scene(job["scene_id"], task.scene, result.scene_model)
                self.view.show_plan(PlanView.from_result(job["id"], job["revision"], result))
                self.view.show_verification(None, None)
                self.job_id, self.shown = job["id"], (job["id"], job["revision"])
            except Exception:  # noqa: BLE001 - the 3D view must never break planning
                log.exception("3D view update failed")

    def scene_selected(self, scene_id: str) -> None:
        """Show a scene with no plan (the page selected it, or a capture was just taken; any thread):
        the 3D view is never blank before a job plans."""
        with self._lock:
            try:
                task = self.scenes.task(scene_id)
                self.view.show_scene(scene_id, task.scene, self.scenes.scene_model(scene_id, _scene_cfg(task)))
                self.view.show_plan(None)
                self.view.show_verification(None, None)
                self.job_id, self.shown = None, None
            except Exception:  # noqa: BLE001 - the 3D view must never break a capture
                log.exception("3D view scene update failed")

    def verified(self, job_id: str, v: dict[str, Any]) -> None:
        """The check after a flight: where the placed object was seen."""
        try:
            self.view.show_verification(v.get("p_seen_world"), v.get("message"))
        except Exception:  # noqa: BLE001
            log.exception("3D view verification update failed")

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
        task = asyncio.ensure_future(self._override_from_click(job_id, ray_origin_world, ray_direction_world, session))
        self._clicks.add(task)               # held until done (the loop keeps only weak references)
        task.add_done_callback(self._clicks.discard)

    async def _override_from_click(self, job_id: str, ray_origin_world, ray_direction_world, session: str) -> None:
        from pipeline.geometry import project_world
        try:
            p_world = await asyncio.to_thread(self.view.handle_click_ray, ray_origin_world, ray_direction_world)
            if p_world is None:
                return     # the ray hit nothing
            job = await self.engine.get(job_id)
            frame = self.scenes.task(job["scene_id"]).scene
            uv, z = project_world(np.asarray(p_world, float)[None], frame.intrinsics, frame.T_world_cam)
            if z[0] <= 0:
                return
            await self.engine.override(job_id, [float(uv[0, 0]), float(uv[0, 1])], via="3d", session=session)
        except DomainError as e:
            await self.engine.emit(job_id, "notice", {"message": f"3D click not used: {e.detail}"}, persist=False)
        except Exception:  # noqa: BLE001
            log.exception("3D click override failed")
