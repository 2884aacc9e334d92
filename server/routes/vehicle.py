"""/api/v1/vehicle: the one vehicle connection (status, connect, disconnect)."""
from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from ..deps import Auth, VehicleDep
from ..errors import responses
from ..schemas import VehicleConnect, VehicleStatusOut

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
