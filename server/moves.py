"""Go to a viewpoint: `POST /vehicle/goto` plans a move of the vehicle body to a target (the
profile's fence and speed checked, its duration said) and moves nothing; only a confirm of that
move, while it is still the current one, flies it. One holder of the vehicle at a time: a move
holds it as `move-<id>` (VehicleManager.reserve), so a job's confirm is refused while it flies and
a goto is refused while a job holds it. Abort (cancel while flying) stops it and holds."""
from __future__ import annotations

import asyncio
import logging
import math
import time
import uuid
from typing import Any

import numpy as np

from .domain_errors import Conflict, InvalidInput, NotConnected, NotFound, VehicleBusy
from .hub import VEHICLE, EventHub

log = logging.getLogger("aermani.console.moves")

PREFIX = "move-"           # a move's holder id on the vehicle link (never a job id: those are hex)
STALE_M = 0.3              # the vehicle moved this far since the move was planned: plan it again


def is_move(holder_id: str | None) -> bool:
    return holder_id is not None and holder_id.startswith(PREFIX)


class Moves:
    def __init__(self, vehicle, hub: EventHub):
        self.vehicle, self.hub = vehicle, hub
        self.current: dict[str, Any] | None = None   # the last move asked for (pending, flying or ended)
        self._from: np.ndarray | None = None          # where the vehicle was when it was planned
        self._task: asyncio.Task | None = None
        self._lock = asyncio.Lock()

    def _publish(self) -> None:
        self.hub.publish(VEHICLE, {"kind": "move", "data": self.current})

    def _executor(self):
        v = self.vehicle
        if v.holder_job_id is not None:
            what = f"move {v.holder_job_id[len(PREFIX):]}" if is_move(v.holder_job_id) else f"job {v.holder_job_id}"
            raise VehicleBusy(f"the vehicle is flying {what}: wait for it or abort it first", holder_job_id=v.holder_job_id)
        ex = v.executor
        if ex is None or v.connecting:
            raise NotConnected("no vehicle is connected: connect one (POST /api/v1/vehicle/connect) or start the console "
                               "with --demo / --vehicle URL")
        if ex.p_body_world is None or not ex._position_fresh():
            raise NotConnected("the vehicle's telemetry is stale: check the link before planning a move")
        return ex

    async def plan(self, position_m: list[float], yaw_deg: float | None) -> dict[str, Any]:
        """A pending move from where the vehicle is now (supersedes a pending one). Moves nothing."""
        from vehicle.safety import VehicleError
        target = np.asarray(position_m, float)
        if target.shape != (3,) or not np.all(np.isfinite(target)):
            raise InvalidInput("position_m must be three finite numbers [x, y, z] in world metres", field="position_m")
        if yaw_deg is not None and not math.isfinite(yaw_deg):
            raise InvalidInput("yaw_deg must be a finite number of degrees (world, from +x towards +y)", field="yaw_deg")
        async with self._lock:
            ex = self._executor()
            p_from = np.array(ex.p_body_world, float)
            landed = not ex.armed or ex.landed_state == "ON_GROUND"
            try:
                m = ex.move_mission(target, yaw_deg, p_from, landed)
            except VehicleError as e:
                raise InvalidInput(f"this move is refused: {e.message}", field="position_m") from None
            if self.current is not None and self.current["state"] == "pending":
                self.current["state"] = "superseded"
            self.current = {"id": uuid.uuid4().hex[:10], "state": "pending", "position_m": [round(float(x), 4) for x in target],
                            "yaw_deg": yaw_deg, "from_m": [round(float(x), 4) for x in p_from],
                            "duration_s": round(m.duration_s, 2), "distance_m": round(float(np.linalg.norm(target - p_from)), 3),
                            "created_at": time.time(), "message": "planned: confirm to fly it", "result": None}
            self._from = p_from
            self._publish()
            return self.current

    def _get(self, move_id: str) -> dict[str, Any]:
        if self.current is None or self.current["id"] != move_id:
            raise Conflict(f"move {move_id} is not the current one (superseded or unknown): plan the move again",
                           state="superseded")
        return self.current

    async def confirm(self, move_id: str) -> dict[str, Any]:
        async with self._lock:
            mv = self._get(move_id)
            if mv["state"] != "pending":
                raise Conflict(f"move {move_id} is {mv['state']}: only a pending move can be confirmed", state=mv["state"])
            ex = self._executor()
            drift = float(np.linalg.norm(np.asarray(ex.p_body_world, float) - self._from))
            if drift > STALE_M:
                mv["state"] = "stale"
                self._publish()
                raise Conflict(f"the vehicle moved {drift:.2f} m since this move was planned: plan it again", state="stale")
            self.vehicle.reserve(PREFIX + move_id)
            mv.update(state="flying", message="flying", confirmed_at=time.time())
            self._publish()
            self._task = asyncio.create_task(self._fly(mv))
            return mv

    async def cancel(self, move_id: str, reason: str = "operator abort") -> dict[str, Any]:
        """A pending move is dropped; a flying one is stopped where it is (hold)."""
        mv = self._get(move_id)
        if mv["state"] == "pending":
            mv.update(state="cancelled", message="cancelled: nothing flew")
        elif mv["state"] == "flying" and self.vehicle.executor is not None:
            self.vehicle.executor.abort(reason)
            mv["message"] = f"abort requested ({reason}): stopping and holding"
        else:
            raise Conflict(f"move {move_id} is {mv['state']}: nothing to cancel", state=mv["state"])
        self._publish()
        return mv

    async def _fly(self, mv: dict[str, Any]) -> None:
        try:
            res = (await self.vehicle.executor.execute_move(mv["position_m"], mv["yaw_deg"])).to_json()
            mv.update(state="done" if res["status"] == "done" else res["status"], message=res["message"], result=res)
        except asyncio.CancelledError:
            self.vehicle.executor.abort("console shutting down")
            raise
        except Exception as e:  # noqa: BLE001 - said on the move, the vehicle released for the next holder
            log.exception("move %s failed", mv["id"])
            mv.update(state="failed", message=f"the move failed unexpectedly: {type(e).__name__}: {e}")
        finally:
            mv["finished_at"] = time.time()
            self.vehicle.release_hold(PREFIX + mv["id"])
            self._publish()

    def get(self, move_id: str) -> dict[str, Any]:
        if self.current is None or self.current["id"] != move_id:
            raise NotFound(f"no move {move_id}: only the current move is kept")
        return self.current

    async def shutdown(self) -> None:
        if self._task is not None and not self._task.done():
            self._task.cancel()
            await asyncio.gather(self._task, return_exceptions=True)
