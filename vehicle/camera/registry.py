"""The camera sources in the project's backend registry (pipeline/registry.py), kind "camera"."""
from __future__ import annotations

from pydantic import BaseModel, Field

from pipeline import registry

KIND = "camera"


class SimCameraOptions(BaseModel):
    port: int = Field(ge=1, le=65535, description="the sim's camera port (its `camera` event)")
    host: str = "127.0.0.1"
    connect_timeout_s: float = Field(2.0, gt=0)


registry.register(registry.Backend(KIND, "sim", "vehicle.camera.sim:SimCamera",
                                   "vehicle.camera.registry:SimCameraOptions",
                                   "the simulated vehicle's RGB-D camera over 127.0.0.1 TCP",
                                   needs_options=True))


def available() -> list[str]:
    return registry.names(KIND)
