"""Outcome vocabulary of a vehicle execution (vehicle-local; the pipeline's Status stays as is)."""
from __future__ import annotations

from enum import Enum


class VehicleStatus(str, Enum):
    DONE = "done"
    ABORTED = "aborted"
    LINK_LOST = "link_lost"
    GEOFENCE_VIOLATION = "geofence_violation"
    SPEED_LIMIT = "speed_limit"
    INVALID_PLAN = "invalid_plan"
    NOT_CONNECTED = "not_connected"
    NOT_HEALTHY = "not_healthy"
    OFFBOARD_REFUSED = "offboard_refused"
    OFFBOARD_LOST = "offboard_lost"
    ARMING_DENIED = "arming_denied"
    TRACKING_ERROR = "tracking_error"
    GRIPPER_FAILED = "gripper_failed"
    TIMEOUT = "timeout"
    POSITION_QUALITY = "position_quality"   # the estimate cannot support the placement tolerance
    SETPOINT_STALL = "setpoint_stall"       # the vehicle stopped receiving our setpoints
    POSE_SOURCE_FAILED = "pose_source_failed"

    def __str__(self) -> str:
        return self.value
