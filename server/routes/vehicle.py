"""/api/v1/vehicle: the one vehicle connection (status with its profile and position quality, connect,
disconnect, the profile's setup) and a move to a viewpoint (goto, confirmed like a plan)."""
from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from ..deps import Auth, MovesDep, VehicleDep
from ..errors import responses
from ..schemas import GotoIn, MoveOut, VehicleConnect, VehicleSetupOut, VehicleStatusOut

router = APIRouter(prefix="/vehicle", tags=["vehicle"])


@router.get("", response_model=VehicleStatusOut, summary="Vehicle status: link, armed, mode, position, battery, holder")
async def status(vehicle: VehicleDep) -> Any:
    return vehicle.status()


@router.post("/connect", response_model=VehicleStatusOut, dependencies=Auth, responses=responses(401, 409, 422),
             summary="Connect to a MAVLink URL (listens and subscribes; arms nothing)")
async def connect(body: VehicleConnect, vehicle: VehicleDep) -> Any:
    await vehicle.connect(body.url, body.timeout_s)
    return vehicle.status()


@router.post("/disconnect", response_model=VehicleStatusOut, dependencies=Auth, responses=responses(401, 409),
             summary="Drop the vehicle connection (refused while a job flies)")
async def disconnect(vehicle: VehicleDep) -> Any:
    await vehicle.disconnect()
    return vehicle.status()


@router.post("/setup", response_model=VehicleSetupOut, dependencies=Auth, responses=responses(401, 409, 422),
             summary="Apply the vehicle profile's setup (the pose source's EKF2 parameters) on a fresh connection; "
                     "lists the parameters the autopilot reads at boot (reboot it; the console reconnects by itself)")
async def setup(vehicle: VehicleDep) -> Any:
    return await vehicle.setup()


@router.post("/goto", response_model=MoveOut, status_code=201, dependencies=Auth, responses=responses(401, 409, 422),
             summary="Plan a move of the vehicle body to a viewpoint (fence and speed checked): moves NOTHING until "
                     "POST /vehicle/goto/{id}/confirm; a new goto supersedes a pending one")
async def goto(body: GotoIn, moves: MovesDep) -> Any:
    return await moves.plan(body.position_m, body.yaw_deg)


@router.post("/goto/{move_id}/confirm", response_model=MoveOut, status_code=202, dependencies=Auth,
             responses=responses(401, 409),
             summary="Fly the pending move (409 when superseded, stale, not pending, or the vehicle is held)")
async def goto_confirm(move_id: str, moves: MovesDep) -> Any:
    return await moves.confirm(move_id)


@router.post("/goto/{move_id}/cancel", response_model=MoveOut, dependencies=Auth, responses=responses(401, 409),
             summary="Drop the pending move, or abort the flying one (it stops where it is and holds)")
async def goto_cancel(move_id: str, moves: MovesDep) -> Any:
    return await moves.cancel(move_id)


@router.get("/goto/{move_id}", response_model=MoveOut, responses=responses(404), summary="The current move")
async def goto_get(move_id: str, moves: MovesDep) -> Any:
    return moves.get(move_id)
