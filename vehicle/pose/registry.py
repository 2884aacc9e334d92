"""The pose sources in the project's backend registry (pipeline/registry.py), kind "pose_source".

Entries name their classes as strings, so this module imports no source and the sources import
no registry."""
from __future__ import annotations

from pipeline import registry
from pipeline.errors import InputError

from .base import PoseSource, PoseSourceError

KIND = "pose_source"
_O = "vehicle.pose.options:"
for _name, _target, _config, _desc in (
        ("vehicle", "vehicle.pose.base:VehicleEstimate", _O + "VehicleEstimateOptions",
         "the autopilot's own estimate (GPS, optical flow...): nothing is sent"),
        ("sitl-truth", "vehicle.pose.sources:SitlTruth", _O + "SitlTruthOptions",
         "PX4 SITL's ground truth with motion-capture-like noise, fed as external vision"),
        ("udp-pose", "vehicle.pose.sources:UdpPose", _O + "UdpPoseOptions",
         "a motion-capture or VIO bridge's JSON datagrams, forwarded as external vision")):
    registry.register(registry.Backend(KIND, _name, _target, _config, _desc))


def available() -> list[str]:
    return registry.names(KIND)


def make(name: str, **options) -> PoseSource:
    """The source, its options validated (PoseSourceError naming an unknown or bad one)."""
    try:
        return registry.create(KIND, name, **options)
    except registry.UnknownBackend:
        raise PoseSourceError(f"unknown pose source {name!r}; available: {', '.join(available())}") from None
    except InputError as e:
        raise PoseSourceError(f"pose source {name!r}: {e}") from None
