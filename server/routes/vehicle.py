"""/api/v1/vehicle: the one vehicle connection (status with its profile and position quality, connect,
disconnect, the profile's setup)."""
from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from ..deps import Auth, VehicleDep
from ..errors import responses
from ..schemas import VehicleConnect, VehicleSetupOut, VehicleStatusOut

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
