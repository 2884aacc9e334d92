"""The pose sources' options (units in the names: metres, radians, Hz, ms)."""
from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class VehicleEstimateOptions(BaseModel):
    """The autopilot's own estimate takes no options."""

    model_config = ConfigDict(extra="forbid")


class _MocapNoise(BaseModel):
    model_config = ConfigDict(extra="forbid")

    sigma_m: float = Field(0.002, ge=0, description="position noise (1 sigma) reported to EKF2")
    sigma_rad: float = Field(0.005, ge=0, description="attitude noise (1 sigma)")


class SitlTruthOptions(_MocapNoise):
    rate_hz: float = Field(100.0, gt=0)
    seed: int | None = None
    velocity: bool = True
    sigma_v_m_s: float = Field(0.01, ge=0)
    ev_delay_ms: float | None = None


class UdpPoseOptions(_MocapNoise):
    port: int = Field(14600, ge=1, le=65535)
    host: str = "127.0.0.1"
