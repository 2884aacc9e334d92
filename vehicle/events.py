"""Typed progress/telemetry events of an execution, and a small fan-out bus for them.

Every event carries `t_s` (time.monotonic() when it was made) and a `kind`; `to_dict()` gives
the JSON the console streams.
"""
from __future__ import annotations

import asyncio
import time
from dataclasses import asdict, dataclass, field
from typing import AsyncIterator


def _now() -> float:
    return time.monotonic()


@dataclass(frozen=True)
class Event:
    t_s: float = field(default_factory=_now, kw_only=True)
    kind: str = field(default="event", init=False)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["kind"] = self.kind
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}


def _kind(name: str):
    def deco(cls):
        cls.kind = name  # class attribute shadows the dataclass default
        return cls
    return deco


@_kind("phase")
@dataclass(frozen=True)
class PhaseEvent(Event):
    phase: str            # connect, health, arm, offboard, takeoff, approach, transit, descent,
    detail: str = ""      # release, retract, hold, land, abort, done


@_kind("position")
@dataclass(frozen=True)
class PositionEvent(Event):
    p_body_world: tuple[float, float, float]
    p_gripper_world: tuple[float, float, float]


@_kind("velocity")
@dataclass(frozen=True)
class VelocityEvent(Event):
    v_world: tuple[float, float, float]


@_kind("armed")
@dataclass(frozen=True)
class ArmedEvent(Event):
    armed: bool


@_kind("flight_mode")
@dataclass(frozen=True)
class FlightModeEvent(Event):
    mode: str


@_kind("battery")
@dataclass(frozen=True)
class BatteryEvent(Event):
    voltage_v: float
    remaining_percent: float


@_kind("setpoint_rate")
@dataclass(frozen=True)
class SetpointRateEvent(Event):
    rate_hz: float
    max_gap_ms: float
    at: str = "executor"  # "vehicle" when measured from the vehicle's echo of the setpoints


@_kind("tracking_error")
@dataclass(frozen=True)
class TrackingErrorEvent(Event):
    error_m: float
    phase: str


@_kind("link")
@dataclass(frozen=True)
class LinkEvent(Event):
    ok: bool
    detail: str = ""


@_kind("release")
@dataclass(frozen=True)
class ReleaseEvent(Event):
    p_gripper_world: tuple[float, float, float]
    error_m: float


@_kind("gripper")
@dataclass(frozen=True)
class GripperEvent(Event):
    state: str            # sent, in_progress, accepted, failed
    detail: str = ""


@_kind("position_quality")
@dataclass(frozen=True)
class PositionQualityEvent(Event):
    sigma_xy_m: float
    sigma_z_m: float
    source: str


@_kind("gates")
@dataclass(frozen=True)
class GatesEvent(Event):
    gates: dict


@_kind("setpoint_stall")
@dataclass(frozen=True)
class SetpointStallEvent(Event):
    age_s: float          # how long the vehicle had seen no new setpoint
    detail: str = ""


@_kind("outcome")
@dataclass(frozen=True)
class OutcomeEvent(Event):
    status: str
    message: str = ""


class EventBus:
    """Fan-out to any number of async subscribers; also keeps the whole log for the report."""

    def __init__(self) -> None:
        self._queues: list[asyncio.Queue] = []
        self.log: list[Event] = []

    def publish(self, ev: Event) -> None:
        self.log.append(ev)
        for q in self._queues:
            q.put_nowait(ev)

    def close(self) -> None:
        for q in self._queues:
            q.put_nowait(None)

    async def subscribe(self) -> AsyncIterator[Event]:
        q: asyncio.Queue = asyncio.Queue()
        self._queues.append(q)
        try:
            while (ev := await q.get()) is not None:
                yield ev
        finally:
            self._queues.remove(q)

    def first(self, kind: str):
        return next((e for e in self.log if e.kind == kind), None)
