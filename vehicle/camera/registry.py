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


class RecordingOptions(BaseModel):
    path: str = Field(description="a ROS 1 .bag, ROS 2 bag folder / .db3, .mcap, or TUM RGB-D folder")
    at_s: float = Field(0.0, ge=0, description="the first frame grab gives: seconds after the first colour frame")
    profile: str | None = Field(None, description="vehicle profile: T_body_cam for a body pose, [frame] for PX4 NED")
    intrinsics: str | None = Field(None, description="intrinsics JSON (a TUM folder needs it)")
    max_skew_ms: float = Field(20.0, gt=0)
    topics: dict[str, str] = Field(default_factory=dict, description="role (colour, depth, colour_info, "
                                   "depth_info, pose) -> topic, when the recording has several")


class RealSenseOptions(BaseModel):
    serial: str | None = None
    width: int = Field(640, gt=0)
    height: int = Field(480, gt=0)
    fps: int = Field(30, gt=0)


class ZedOptions(BaseModel):
    serial: int | None = None
    fps: int = Field(30, gt=0)


registry.register(registry.Backend(KIND, "recording", "vehicle.camera.recorded.source:RecordedCamera",
                                   "vehicle.camera.registry:RecordingOptions",
                                   "a recording (ROS 1 / ROS 2 bag, MCAP, TUM folder) played frame by frame, "
                                   "its own poses in frame.meta", needs_options=True))
registry.register(registry.Backend(KIND, "realsense", "vehicle.camera.realsense:RealSenseCamera",
                                   "vehicle.camera.registry:RealSenseOptions",
                                   "Intel RealSense via pyrealsense2, depth aligned to colour"))
registry.register(registry.Backend(KIND, "zed", "vehicle.camera.zed:ZedCamera", "vehicle.camera.registry:ZedOptions",
                                   "Stereolabs ZED via the ZED SDK's pyzed (installed with the SDK)"))


def available() -> list[str]:
    return registry.names(KIND)
