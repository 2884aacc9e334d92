"""/api/v1/vehicle: the one vehicle connection (status, connect, disconnect)."""
from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from ..deps import Auth, ConsoleDep
from ..errors import responses
from ..schemas import VehicleConnect, VehicleStatusOut

router = APIRouter(prefix="/vehicle", tags=["vehicle"])


@router.get("", response_model=VehicleStatusOut, summary="Vehicle status: link, armed, mode, position, battery, holder")
async def status(c: ConsoleDep) -> Any:
    return c.vehicle.status()


@router.post("/connect", response_model=VehicleStatusOut, dependencies=Auth, responses=responses(401, 409, 422),
             summary="Connect to a MAVLink URL (listens and subscribes; arms nothing)")
async def connect(body: VehicleConnect, c: ConsoleDep) -> Any:
    await c.vehicle.connect(body.url, body.timeout_s)
    return c.vehicle.status()


@router.post("/disconnect", response_model=VehicleStatusOut, dependencies=Auth, responses=responses(401, 409),
             summary="Drop the vehicle connection (refused while a job flies)")
async def disconnect(c: ConsoleDep) -> Any:
    await c.vehicle.disconnect()
    return c.vehicle.status()
