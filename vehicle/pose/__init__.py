"""Pose sources: where the vehicle's position comes from, by name.

`vehicle` (default) - the autopilot's own estimate (GPS, optical flow...): nothing is sent.
`sitl-truth`         - PX4 SITL's ground truth (HIL_STATE_QUATERNION) with motion-capture-like noise,
                       fed to PX4 as external vision through MAVSDK's Mocap plugin: SITL flies the
                       lab configuration (motion capture / VIO into EKF2).
`udp-pose`           - a real external positioning client behind the same interface: poses from a
                       motion-capture or VIO bridge as JSON datagrams, forwarded the same way.

A source that feeds the vehicle also names the EKF2 parameters it needs (`ekf2_params`); the
executor sets them on connect (`apply_params`) and waits for the estimate to settle on them.
"""
from __future__ import annotations

from .base import PoseSource, PoseSourceError, EKF2_VISION_PARAMS  # noqa: F401
from .registry import available, make  # noqa: F401
