"""One flight's state, made fresh by every `Executor.execute()`, and the exceptions that end a flight
early. Nothing here does I/O."""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from .quality import Gates
from .setpoints import OffboardSetpoints, SetpointEcho
from .status import VehicleStatus
from .streamer import SetpointStreamer


@dataclass(eq=False)
class Flight:
    stall_detect_s: float
    t0_s: float = field(default_factory=time.monotonic)
    abort_reason: str | None = None      # set by Executor.abort(); acted on at the next stream tick
    aborting: bool = False               # the abort manoeuvre is being flown (do not abort it again)
    phases: list[str] = field(default_factory=list)
    offboard: OffboardSetpoints | None = None
    streamer: SetpointStreamer | None = None
    last_setpoint: tuple[np.ndarray, np.ndarray] | None = None  # (p_body_world, v_world) last streamed
    t_offboard_s: float = math.inf       # when the mission run started (offboard just entered)
    armed_by_us: bool = False
    left_ground: bool = False
    gates: Gates | None = None
    max_tracking_error_m: float = 0.0
    gripper_info: dict | None = None     # sent / in-progress / accepted times of the release command
    release_p_world: np.ndarray | None = None  # measured gripper point when the vehicle accepted the release
    release_t_s: float | None = None
    release_yaw_world_deg: float | None = None  # measured heading (world ENU yaw) when the release was accepted
    echo: SetpointEcho = field(init=False)

    def __post_init__(self) -> None:
        self.echo = SetpointEcho(self.stall_detect_s)

    @property
    def sends(self) -> list[float]:
        """time.monotonic() of each setpoint the streamer sent (the send calls, not what arrived)."""
        return self.streamer.send_times if self.streamer is not None else []

    @property
    def phase(self) -> str:
        return self.phases[-1] if self.phases else ""


class FlightStop(Exception):
    """Ends the flight with this status (link lost, offboard lost, refused, timeout...)."""

    def __init__(self, status: VehicleStatus, message: str):
        super().__init__(message)
        self.status, self.message = status, message


class AbortRequested(Exception):
    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


class SetpointStall(Exception):
    """The vehicle stopped receiving our setpoints (seen in its echo)."""

    def __init__(self, age_s: float, sent: int, phase: str = ""):
        super().__init__(f"no new setpoint at the vehicle for {age_s:.2f} s")
        self.age_s, self.sent, self.phase = age_s, sent, phase


class TrackingAbort(Exception):
    """Abort and climb: tracking error past the bound, or a gate that never passed."""

    def __init__(self, err_m: float, phase: str, why: str = ""):
        self.message = why or (f"tracking error {err_m:.3f} m during {phase} exceeded the bound: "
                               "aborted and climbed to the safe altitude")
        super().__init__(self.message)
