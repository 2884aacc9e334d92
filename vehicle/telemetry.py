"""The vehicle's latest state as MAVSDK reports it - position and velocity in the world frame, armed,
flight mode, landed state, health - and its position quality (ODOMETRY covariance, ESTIMATOR_STATUS
accuracy as a fallback). Publishes the telemetry events. Listens only; sends nothing."""
from __future__ import annotations

import math
import time

import numpy as np

from . import frames
from .events import ArmedEvent, BatteryEvent, EventBus, FlightModeEvent, LinkEvent, PositionEvent, VelocityEvent
from .quality import PositionQuality, quality_from_estimator_status, quality_from_odometry


def tup(a) -> tuple[float, float, float]:
    return tuple(round(float(x), 4) for x in a)


class Telemetry:
    def __init__(self, cfg, bus: EventBus):
        self.cfg, self.bus = cfg, bus
        self.p_body_world: np.ndarray | None = None
        self.v_world = np.zeros(3)
        self.t_position_s = -math.inf
        self.yaw_ned_deg: float | None = None   # PX4's heading (ATTITUDE), deg
        self.armed: bool | None = None
        self.flight_mode: str | None = None
        self.landed_state: str | None = None
        self.health = None
        self.link_ok = False
        self.quality: PositionQuality | None = None
        self.t_quality_s = -math.inf
        self._last_pub = {"position": -math.inf, "battery": -math.inf}

    def watchers(self, telemetry) -> list:
        """The coroutines that follow a MAVSDK TelemetryAsync; run each as a task."""
        return [self._watch_position(telemetry), self._watch_armed(telemetry), self._watch_mode(telemetry),
                self._watch_landed(telemetry), self._watch_battery(telemetry), self._watch_health(telemetry),
                self._watch_attitude(telemetry)]

    def position_fresh(self) -> bool:
        return time.monotonic() - self.t_position_s <= self.cfg.stale_telemetry_s

    def position_age_s(self) -> float:
        return time.monotonic() - self.t_position_s

    # ------------------------------------------------------------------ position quality
    def on_odometry(self, f: dict) -> None:
        q = quality_from_odometry(f.get("pose_covariance"))
        if q is not None:
            self._set_quality(q)

    def on_estimator_status(self, f: dict) -> None:
        if self.quality is not None and self.quality.source.startswith("ODOMETRY") and \
                time.monotonic() - self.t_quality_s < 1.0:
            return  # the covariance is the better source while it flows
        q = quality_from_estimator_status(f)
        if q is not None:
            self._set_quality(q)

    def quality_fresh(self, max_age_s: float = 1.0) -> bool:
        return self.quality is not None and time.monotonic() - self.t_quality_s < max_age_s

    def _set_quality(self, q: PositionQuality) -> None:
        self.quality = q
        self.t_quality_s = time.monotonic()

    # ------------------------------------------------------------------ MAVSDK subscriptions
    async def _watch_position(self, telemetry) -> None:
        period = 1.0 / self.cfg.telemetry_event_rate_hz
        async for pv in telemetry.subscribe_position_velocity_ned():
            now = time.monotonic()
            p_ned = (pv.position.north_m, pv.position.east_m, pv.position.down_m)
            v_ned = (pv.velocity.north_m_s, pv.velocity.east_m_s, pv.velocity.down_m_s)
            self.p_body_world = frames.ned_to_world(p_ned, self.cfg.T_world_home)
            self.v_world = frames.vel_ned_to_world(v_ned, self.cfg.T_world_home)
            self.t_position_s = now
            if not self.link_ok:
                self.link_ok = True
                self.bus.publish(LinkEvent(ok=True, detail="telemetry back; not resuming: re-plan and confirm to fly again"))
            if now - self._last_pub["position"] >= period:
                self._last_pub["position"] = now
                pg = frames.body_to_gripper(self.p_body_world, self.cfg.p_body_gripper)
                self.bus.publish(PositionEvent(p_body_world=tup(self.p_body_world), p_gripper_world=tup(pg)))
                self.bus.publish(VelocityEvent(v_world=tup(self.v_world)))

    async def _watch_attitude(self, telemetry) -> None:
        async for e in telemetry.subscribe_attitude_euler():
            self.yaw_ned_deg = float(e.yaw_deg)

    async def _watch_armed(self, telemetry) -> None:
        async for armed in telemetry.subscribe_armed():
            if armed != self.armed:
                self.armed = bool(armed)
                self.bus.publish(ArmedEvent(armed=self.armed))

    async def _watch_mode(self, telemetry) -> None:
        async for mode in telemetry.subscribe_flight_mode():
            name = getattr(mode, "name", str(mode))
            if name != self.flight_mode:
                self.flight_mode = name
                self.bus.publish(FlightModeEvent(mode=name))

    async def _watch_landed(self, telemetry) -> None:
        async for ls in telemetry.subscribe_landed_state():
            self.landed_state = getattr(ls, "name", str(ls))

    async def _watch_battery(self, telemetry) -> None:
        async for b in telemetry.subscribe_battery():
            now = time.monotonic()
            if now - self._last_pub["battery"] >= 1.0:
                self._last_pub["battery"] = now
                self.bus.publish(BatteryEvent(voltage_v=float(b.voltage_v), remaining_percent=float(b.remaining_percent)))

    async def _watch_health(self, telemetry) -> None:
        async for h in telemetry.subscribe_health():
            self.health = h
