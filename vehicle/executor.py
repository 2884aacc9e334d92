"""Execute a placement plan on a PX4 vehicle through MAVSDK (offboard position + velocity setpoints).

Flight: [takeoff if landed] -> [straight move to the plan start if away from it] -> transit ->
vertical descent -> release the gripper at the release point -> vertical retract -> hold or land.

Nothing moves until `execute()` is called with a plan that passed the fence and speed checks:
construction does no I/O, `connect()` only listens and subscribes to telemetry.

Safety behaviours (each has a test in tests/vehicle):
  * geofence + max speed checked on the whole mission before arming;
  * `abort()` at any moment: hold where it is, or climb to a safe altitude (config.abort_action);
  * no position for > stale_telemetry_s -> link_lost within a tick; the setpoint stream is torn
    down so nothing resumes on its own when the link comes back;
  * tracking error above tracking_error_max_m during descent -> abort and climb;
  * offboard refused / arming denied / command timeout / vehicle leaving offboard -> a clear
    status, the vehicle left holding (or disarmed on the ground if it never left it).
"""
from __future__ import annotations

import asyncio
import math
import time
from dataclasses import dataclass, field
from typing import Any, AsyncIterator

import numpy as np

from pipeline.trajectory import Trajectory

from . import frames
from .events import (ArmedEvent, BatteryEvent, Event, EventBus, FlightModeEvent, LinkEvent, OutcomeEvent,
                     PhaseEvent, PositionEvent, ReleaseEvent, SetpointRateEvent, TrackingErrorEvent, VelocityEvent)
from .mission import Mission, build_mission, straight_move
from .safety import Geofence, VehicleError, check_fence, check_speed
from .status import VehicleStatus
from .streamer import SetpointStreamer

DEFAULT_URL = "udpin://0.0.0.0:14540"


@dataclass
class ExecutorConfig:
    connection_url: str = DEFAULT_URL
    connect_timeout_s: float = 10.0
    health_timeout_s: float = 10.0
    command_timeout_s: float = 5.0
    setpoint_rate_hz: float = 20.0
    T_world_home: np.ndarray = field(default_factory=lambda: np.eye(4))
    p_body_gripper: tuple[float, float, float] = frames.DEFAULT_P_BODY_GRIPPER
    geofence: Geofence = field(default_factory=Geofence)
    max_speed_m_s: float = 2.0
    start_tolerance_m: float = 0.3      # farther than this from the plan start -> straight move first
    move_speed_m_s: float = 0.5         # takeoff / approach / abort-climb speed
    move_accel_m_s2: float = 0.5
    stale_telemetry_s: float = 0.8      # no position for this long = link lost (reported < 1 s)
    tracking_error_max_m: float = 0.15  # during descent and release
    approach_tolerance_m: float = 0.05  # settled at the approach pose before descending...
    approach_max_speed_m_s: float = 0.1
    settle_wait_s: float = 6.0          # ...or abort + climb after this long
    release_tolerance_m: float = 0.01   # gripper within this of the release point before opening
    release_max_speed_m_s: float = 0.05
    release_wait_s: float = 4.0         # give up (abort + climb) if it never settles there
    gripper_instance: int = 1
    abort_action: str = "hold"          # "hold" | "climb"
    safe_z_world: float = 2.0           # gripper altitude an abort climbs to (never lower than now)
    end_action: str = "hold"            # "hold" | "land"
    telemetry_event_rate_hz: float = 10.0
    realtime_stream: bool = True        # ask for SCHED_FIFO for the setpoint thread (falls back quietly)
    stream_spin_s: float = 0.005        # yield-spin this long before each send deadline (VM wake-up latency)

    def __post_init__(self) -> None:
        if self.abort_action not in ("hold", "climb"):
            raise ValueError(f"abort_action must be 'hold' or 'climb', got {self.abort_action!r}")
        if self.end_action not in ("hold", "land"):
            raise ValueError(f"end_action must be 'hold' or 'land', got {self.end_action!r}")
        if not (2.0 < self.setpoint_rate_hz <= 100.0):
            raise ValueError("setpoint_rate_hz must be in (2, 100]: PX4 leaves offboard below 2 Hz")


@dataclass
class ExecutionResult:
    status: VehicleStatus
    message: str = ""
    release_p_world: list[float] | None = None   # measured gripper point when the gripper opened
    release_error_m: float | None = None          # vs the plan's release point
    setpoint_rate_hz: float = 0.0
    setpoint_interval_p99_ms: float = 0.0
    max_gap_ms: float = 0.0
    setpoints_sent: int = 0
    duration_s: float = 0.0
    max_tracking_error_m: float = 0.0
    phases: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.status == VehicleStatus.DONE

    def to_json(self) -> dict[str, Any]:
        return {"status": str(self.status), "message": self.message, "release_p_world": self.release_p_world,
                "release_error_m": self.release_error_m, "setpoint_rate_hz": round(self.setpoint_rate_hz, 2),
                "setpoint_interval_p99_ms": round(self.setpoint_interval_p99_ms, 2),
                "max_gap_ms": round(self.max_gap_ms, 2), "setpoints_sent": self.setpoints_sent,
                "duration_s": round(self.duration_s, 3), "max_tracking_error_m": round(self.max_tracking_error_m, 4),
                "phases": self.phases}


def interval_stats(t_s: list[float]) -> tuple[float, float, float]:
    """(rate_hz, p99 interval ms, max gap ms) of a list of send times."""
    if len(t_s) < 2:
        return 0.0, 0.0, 0.0
    t = np.asarray(t_s)
    d = np.diff(t)
    return float((len(t) - 1) / (t[-1] - t[0])), float(np.percentile(d, 99) * 1e3), float(d.max() * 1e3)


class _Stop(Exception):
    def __init__(self, status: VehicleStatus, message: str):
        self.status, self.message = status, message


class Executor:
    def __init__(self, config: ExecutorConfig | None = None):
        self.cfg = config or ExecutorConfig()
        self._streamer: SetpointStreamer | None = None
        self._sends: list[float] = []
        self.bus = EventBus()
        self._mavsdk = None
        self._system = None
        self._tasks: list[asyncio.Task] = []
        self._offboard = None
        self._abort_reason: str | None = None
        self._stall_stream = False
        # latest telemetry
        self.p_body_world: np.ndarray | None = None
        self.v_world = np.zeros(3)
        self.t_position_s = -math.inf
        self.armed: bool | None = None
        self.flight_mode: str | None = None
        self.landed_state: str | None = None
        self.health = None
        self.link_ok = False
        self._last_pub = {"position": -math.inf, "battery": -math.inf}

    # ------------------------------------------------------------------ public
    def events(self) -> AsyncIterator[Event]:
        return self.bus.subscribe()

    def abort(self, reason: str = "operator abort") -> None:
        """Request an abort; the streaming loop acts on it at its next tick (<= 1/rate s)."""
        self._abort_reason = reason

    async def connect(self) -> None:
        """Listen on the URL, wait for the autopilot and start telemetry. Sends no command."""
        from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
        from mavsdk.asyncio.plugins.action import ActionAsync
        from mavsdk.asyncio.plugins.gripper import GripperAsync
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

        self.bus.publish(PhaseEvent(phase="connect", detail=self.cfg.connection_url))
        self._mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            await self._mavsdk.add_any_connection(self.cfg.connection_url)
        except Exception as e:  # noqa: BLE001 - MavsdkConnectionError and friends
            raise VehicleError(VehicleStatus.NOT_CONNECTED, f"cannot open {self.cfg.connection_url}: {e}") from None
        system = await self._mavsdk.first_autopilot(timeout_s=self.cfg.connect_timeout_s)
        if system is None:
            raise VehicleError(VehicleStatus.NOT_CONNECTED,
                               f"no autopilot heard on {self.cfg.connection_url} within {self.cfg.connect_timeout_s:.0f} s: "
                               "is the vehicle (or `aermani-place sim-vehicle`) running and sending to this port?")
        self._system = system
        self._telemetry = TelemetryAsync(system)
        self._action = ActionAsync(system)
        self._gripper = GripperAsync(system)
        for coro in (self._watch_position(), self._watch_armed(), self._watch_mode(), self._watch_landed(),
                     self._watch_battery(), self._watch_health()):
            self._tasks.append(asyncio.create_task(coro))
        self.link_ok = True

    async def close(self) -> None:
        for t in self._tasks:
            t.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        self._tasks.clear()
        self._teardown_stream()
        self.bus.close()
        if self._mavsdk is not None:
            self._mavsdk.destroy()
            self._mavsdk = None

    async def __aenter__(self) -> "Executor":
        return self

    async def __aexit__(self, *exc) -> None:
        await self.close()

    # ------------------------------------------------------------------ telemetry
    async def _watch_position(self) -> None:
        period = 1.0 / self.cfg.telemetry_event_rate_hz
        async for pv in self._telemetry.subscribe_position_velocity_ned():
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
                self.bus.publish(PositionEvent(p_body_world=_tup(self.p_body_world), p_gripper_world=_tup(pg)))
                self.bus.publish(VelocityEvent(v_world=_tup(self.v_world)))

    async def _watch_armed(self) -> None:
        async for armed in self._telemetry.subscribe_armed():
            if armed != self.armed:
                self.armed = bool(armed)
                self.bus.publish(ArmedEvent(armed=self.armed))

    async def _watch_mode(self) -> None:
        async for mode in self._telemetry.subscribe_flight_mode():
            name = getattr(mode, "name", str(mode))
            if name != self.flight_mode:
                self.flight_mode = name
                self.bus.publish(FlightModeEvent(mode=name))

    async def _watch_landed(self) -> None:
        async for ls in self._telemetry.subscribe_landed_state():
            self.landed_state = getattr(ls, "name", str(ls))

    async def _watch_battery(self) -> None:
        async for b in self._telemetry.subscribe_battery():
            now = time.monotonic()
            if now - self._last_pub["battery"] >= 1.0:
                self._last_pub["battery"] = now
                self.bus.publish(BatteryEvent(voltage_v=float(b.voltage_v), remaining_percent=float(b.remaining_percent)))

    async def _watch_health(self) -> None:
        async for h in self._telemetry.subscribe_health():
            self.health = h

    def _position_fresh(self) -> bool:
        return time.monotonic() - self.t_position_s <= self.cfg.stale_telemetry_s

    # ------------------------------------------------------------------ checks
    def check_plan(self, plan: Trajectory) -> None:
        """Fence + speed on the plan alone (no vehicle state needed). Raises VehicleError."""
        p_body = frames.gripper_to_body(plan.p_world, self.cfg.p_body_gripper)
        check_fence(plan.p_world, self.cfg.geofence, "the plan (gripper)", plan.t_s)
        check_fence(p_body, self.cfg.geofence, "the plan (vehicle body)", plan.t_s)
        check_speed(plan.t_s, plan.p_world, plan.v_world, self.cfg.max_speed_m_s, "the plan")

    def check_mission(self, m: Mission) -> None:
        check_fence(m.p_body_world, self.cfg.geofence, "the mission (vehicle body, incl. takeoff/approach)", m.t_s)
        # On the ground the nominal gripper point lies below the body's resting height (home is
        # the body's landed position), so the gripper is fence-checked once airborne.
        air = np.array([ph != "takeoff" for ph in m.phase])
        check_fence(m.p_gripper_world[air], self.cfg.geofence, "the mission (gripper)", m.t_s[air])
        check_speed(m.t_s, m.p_body_world, m.v_world, self.cfg.max_speed_m_s, "the mission")

    # ------------------------------------------------------------------ execute
    async def execute(self, plan: Trajectory) -> ExecutionResult:
        """Fly the plan. Returns the outcome; never raises for a vehicle-side failure."""
        t0 = time.monotonic()
        self._abort_reason = None
        self._streamer: SetpointStreamer | None = None
        self._sends: list[float] = []
        self._phases: list[str] = []
        self._release_p: np.ndarray | None = None
        self._max_track = 0.0
        self._armed_by_us = False
        self._left_ground = False
        try:
            if not isinstance(plan, Trajectory):
                raise VehicleError(VehicleStatus.INVALID_PLAN, "execute() needs a pipeline.trajectory.Trajectory")
            self.check_plan(plan)
            if self._system is None:
                raise VehicleError(VehicleStatus.NOT_CONNECTED, "not connected: call connect() first")
            status, msg = await self._fly(plan)
        except VehicleError as e:
            status, msg = e.vehicle_status, e.message
        except _Stop as e:
            status, msg = e.status, e.message
        res = self._result(status, msg, plan if isinstance(plan, Trajectory) else None, time.monotonic() - t0)
        self.bus.publish(OutcomeEvent(status=str(res.status), message=res.message))
        return res

    def _result(self, status, msg, plan, duration_s) -> ExecutionResult:
        rate, p99, gap = interval_stats(self._sends)
        res = ExecutionResult(status=status, message=msg, setpoint_rate_hz=rate, setpoint_interval_p99_ms=p99,
                              max_gap_ms=gap, setpoints_sent=len(self._sends), duration_s=duration_s,
                              max_tracking_error_m=self._max_track, phases=list(self._phases))
        if self._release_p is not None and plan is not None:
            res.release_p_world = [round(float(x), 4) for x in self._release_p]
            res.release_error_m = round(float(np.linalg.norm(self._release_p - plan.release_p_world)), 4)
        return res

    def _phase(self, name: str, detail: str = "") -> None:
        if not self._phases or self._phases[-1] != name:
            self._phases.append(name)
            self.bus.publish(PhaseEvent(phase=name, detail=detail))

    async def _cmd(self, coro, what: str, timeout_status=VehicleStatus.TIMEOUT):
        """Await a MAVSDK command with our own timeout on top of MAVSDK's retries."""
        try:
            return await asyncio.wait_for(coro, self.cfg.command_timeout_s)
        except asyncio.TimeoutError:
            raise _Stop(timeout_status, f"{what}: no answer from the vehicle within {self.cfg.command_timeout_s:.0f} s") from None

    async def _wait_position(self, timeout_s: float) -> None:
        t_end = time.monotonic() + timeout_s
        while not self._position_fresh():
            if time.monotonic() > t_end:
                raise _Stop(VehicleStatus.NOT_HEALTHY, f"no local position from the vehicle within {timeout_s:.0f} s")
            await asyncio.sleep(0.05)

    async def _wait_healthy(self) -> None:
        self._phase("health")
        t_end = time.monotonic() + self.cfg.health_timeout_s
        while True:
            h = self.health
            if h is not None and h.is_armable and h.is_local_position_ok:
                return
            if time.monotonic() > t_end:
                why = "no health report" if h is None else \
                    f"armable={h.is_armable}, local_position_ok={h.is_local_position_ok}"
                raise _Stop(VehicleStatus.NOT_HEALTHY, f"vehicle not ready to arm after {self.cfg.health_timeout_s:.0f} s ({why}); "
                                                       "check pre-arm messages on the vehicle")
            await asyncio.sleep(0.1)

    async def _fly(self, plan: Trajectory) -> tuple[VehicleStatus, str]:
        from mavsdk.asyncio.plugins.action import ActionError
        from mavsdk.asyncio.plugins.offboard import OffboardAsync, OffboardError

        await self._wait_position(min(self.cfg.health_timeout_s, 3.0))
        t_end = time.monotonic() + 2.0
        while (self.armed is None or self.landed_state is None) and time.monotonic() < t_end:
            await asyncio.sleep(0.05)  # armed / landed state arrive with the first heartbeats
        landed = not self.armed or self.landed_state in ("ON_GROUND",)
        mission = build_mission(plan, self.p_body_world, landed, p_body_gripper=self.cfg.p_body_gripper,
                                start_tolerance_m=self.cfg.start_tolerance_m, move_speed_m_s=self.cfg.move_speed_m_s,
                                move_accel_m_s2=self.cfg.move_accel_m_s2)
        self.check_mission(mission)  # everything we will command, before anything is armed
        if not self.armed:
            await self._wait_healthy()

        self._offboard = OffboardAsync(self._system)
        # PX4 rule: setpoints must already stream before offboard starts; the streamer sends the
        # first one synchronously in start() and keeps sending it while arm/offboard are in flight.
        self._streamer = SetpointStreamer(self._send_sync, self.cfg.setpoint_rate_hz, mission.sample(0.0)[0],
                                          realtime=self.cfg.realtime_stream, spin_s=self.cfg.stream_spin_s).start()
        self._sends = self._streamer.send_times
        self._stream_sp = (mission.sample(0.0)[0], np.zeros(3))
        try:
            if not self.armed:
                self._phase("arm")
                try:
                    await self._cmd(self._action.arm(), "arm")
                except ActionError as e:
                    st = VehicleStatus.TIMEOUT if e.result.name == "TIMEOUT" else VehicleStatus.ARMING_DENIED
                    raise _Stop(st, f"arming refused by the vehicle ({e.result.name}): check its pre-arm messages") from None
                self._armed_by_us = True
            self._phase("offboard")
            try:
                await self._cmd(self._offboard.start(), "offboard start")
            except OffboardError as e:
                st = VehicleStatus.TIMEOUT if e.result.name == "TIMEOUT" else VehicleStatus.OFFBOARD_REFUSED
                raise _Stop(st, f"the vehicle refused offboard mode ({e.result.name}); it stays as it was") from None
        except _Stop as e:
            await self._leave_holding(on_ground=True)
            raise e
        try:
            status, msg = await self._run_mission(mission)
        except _Stop as e:
            status, msg = e.status, e.message
        if status == VehicleStatus.LINK_LOST:
            return status, msg  # nothing to command: the stream is already torn down
        if status in (VehicleStatus.DONE,) and self.cfg.end_action == "land":
            self._phase("land")
            try:
                await self._cmd(self._action.land(), "land")
            except (ActionError, _Stop) as e:
                return VehicleStatus.TIMEOUT, f"placement done but land failed: {e}"
            self._teardown_stream()
            return status, msg
        await self._leave_holding(on_ground=False)
        return status, msg

    def _send_sync(self, p_body_world: np.ndarray, v_world: np.ndarray) -> None:
        """Runs on the streamer thread: world body setpoint -> PX4 local NED -> MAVSDK."""
        from mavsdk.asyncio.plugins.offboard import PositionNedYaw, VelocityNedYaw
        off = self._offboard
        if off is None:
            return
        n, e, d = (float(x) for x in frames.world_to_ned(p_body_world, self.cfg.T_world_home))
        vn, ve, vd = (float(x) for x in frames.vel_world_to_ned(v_world, self.cfg.T_world_home))
        # the synchronous plugin under the async wrapper: same MAVSDK instance that start() checks
        off._plugin.set_position_velocity_ned(PositionNedYaw(n, e, d, 0.0), VelocityNedYaw(vn, ve, vd, 0.0))

    def _teardown_stream(self) -> None:
        """Stop MAVSDK's own setpoint resending too, so nothing flows if the link comes back."""
        if self._streamer is not None:
            self._streamer.stop()
        if self._offboard is not None:
            self._offboard.destroy()
            self._offboard = None

    async def _leave_holding(self, on_ground: bool) -> None:
        """Leave offboard for PX4 Hold (or disarm if we armed it and it never left the ground)."""
        try:
            if on_ground and self._armed_by_us and not self._left_ground:
                self._teardown_stream()
                await asyncio.wait_for(self._action.disarm(), self.cfg.command_timeout_s)
                return
            self._phase("hold")
            if self._offboard is not None and self.flight_mode == "OFFBOARD":
                await asyncio.wait_for(self._offboard.stop(), self.cfg.command_timeout_s)
            elif self.flight_mode != "HOLD" and not on_ground:
                await asyncio.wait_for(self._action.hold(), self.cfg.command_timeout_s)
            t_end = time.monotonic() + 2.0
            while self.flight_mode == "OFFBOARD" and time.monotonic() < t_end:
                await asyncio.sleep(0.05)  # the mode shows in the next heartbeat
        except Exception:  # noqa: BLE001 - best effort; PX4's own failsafe takes over when offboard stops
            pass
        finally:
            self._teardown_stream()

    async def _stream(self, profile, until, period_s: float, on_tick=None):
        """Stream profile(t) on a monotonic schedule (absolute deadlines, missed ticks skipped, never
        bursted) until until(t) is true. Watches link, mode and abort every tick."""
        t0 = time.monotonic()
        k = 0
        last_rate_pub = t0
        while True:
            now = time.monotonic()
            if not self._position_fresh():
                self.link_ok = False
                age = now - self.t_position_s
                self._teardown_stream()
                self._phase("link_lost")
                self.bus.publish(LinkEvent(ok=False, detail=f"no position for {age:.2f} s"))
                raise _Stop(VehicleStatus.LINK_LOST, f"link lost: no position from the vehicle for {age:.2f} s; "
                                                     "the executor stopped and will not resume on its own")
            if self.flight_mode is not None and self.flight_mode != "OFFBOARD" and now - self._offboard_t0 > 1.0:
                self._teardown_stream()
                raise _Stop(VehicleStatus.OFFBOARD_LOST,
                            f"the vehicle left offboard (now {self.flight_mode}): failsafe or pilot takeover; "
                            "not fighting it, leaving it holding")
            t = now - t0
            if until(t):
                return
            p, v = profile(t)
            self._stream_sp = (p, v)
            if on_tick is not None:
                on_tick(t, p)
            if self._stall_stream and self._offboard is not None:
                self._teardown_stream()  # test hook: the stream really stops (MAVSDK's own resend too)
            elif self._streamer is not None:
                self._streamer.set_target(p, v)
            if now - last_rate_pub >= 1.0 and len(self._sends) > 2:
                last_rate_pub = now
                recent = [s for s in self._sends if s >= now - 1.0]
                rate, _, gap = interval_stats(recent)
                self.bus.publish(SetpointRateEvent(rate_hz=round(rate, 2), max_gap_ms=round(gap, 1)))
            k += 1
            t_next = t0 + k * period_s
            now = time.monotonic()
            if t_next < now:  # overran: skip to the next future tick instead of bursting
                k = int(math.ceil((now - t0) / period_s))
                t_next = t0 + k * period_s
            await asyncio.sleep(t_next - now)
            if self._abort_reason is not None and not getattr(self, "_aborting", False):
                raise _AbortRequested(self._abort_reason)

    async def _run_mission(self, m: Mission) -> tuple[VehicleStatus, str]:
        period = 1.0 / self.cfg.setpoint_rate_hz
        self._offboard_t0 = time.monotonic()
        self._aborting = False
        self._left_ground = True
        # Gates: the mission clock stops at a gate until its condition holds, then runs on shifted
        # by the wait. At the approach pose: settled before the descent starts (so descent tracking
        # error measures drift, not transit lag). At the release point: settled, then the gripper opens.
        gates = [("approach", m.t_descent_s)] if m.t_descent_s is not None and m.t_descent_s < m.t_release_s else []
        gates.append(("release", m.t_release_s))
        st = {"gate": 0, "shift": 0.0, "frozen_at": None, "gripper": None, "phase": m.phase[0]}
        released = lambda: self._release_p is not None  # noqa: E731

        def mission_time(t: float) -> float:
            tm = t - st["shift"]
            if st["gate"] < len(gates):
                tm = min(tm, gates[st["gate"]][1])
            return tm

        def profile(t: float):
            tm = mission_time(t)
            p, v, ph = m.sample(tm)
            frozen = st["gate"] < len(gates) and t - st["shift"] >= gates[st["gate"]][1]
            if frozen and st["frozen_at"] is None:
                st["frozen_at"] = t
            if frozen:
                st["phase"] = "settle" if gates[st["gate"]][0] == "approach" else "release"
                return p, np.zeros(3)
            st["phase"] = ph
            return p, v

        def pass_gate(t: float) -> None:
            st["shift"] = t - gates[st["gate"]][1]
            st["gate"] += 1
            st["frozen_at"] = None

        def on_tick(t: float, p_sp: np.ndarray) -> None:
            ph = st["phase"]
            self._phase(ph)
            if self.p_body_world is None:
                return
            err = float(np.linalg.norm(self.p_body_world - p_sp))
            if ph in ("descent", "release"):
                self._max_track = max(self._max_track, err)
                self.bus.publish(TrackingErrorEvent(error_m=round(err, 4), phase=ph))
                if err > self.cfg.tracking_error_max_m and not released():
                    raise _TrackingAbort(err, ph)
            if st["frozen_at"] is None:
                return
            speed = float(np.linalg.norm(self.v_world))
            waited = t - st["frozen_at"]
            if gates[st["gate"]][0] == "approach":
                if err <= self.cfg.approach_tolerance_m and speed <= self.cfg.approach_max_speed_m_s:
                    pass_gate(t)
                elif waited > self.cfg.settle_wait_s:
                    raise _TrackingAbort(err, "settle", f"did not settle within {self.cfg.approach_tolerance_m * 100:.0f} cm "
                                                        f"of the approach pose in {self.cfg.settle_wait_s:.0f} s "
                                                        f"(off by {err:.3f} m): aborted and climbed")
                return
            pg = frames.body_to_gripper(self.p_body_world, self.cfg.p_body_gripper)
            e_rel = float(np.linalg.norm(pg - m.release_p_world))
            if e_rel <= self.cfg.release_tolerance_m and speed <= self.cfg.release_max_speed_m_s:
                self._release_p = pg
                pass_gate(t)
                self.bus.publish(ReleaseEvent(p_gripper_world=_tup(pg), error_m=round(e_rel, 4)))
                st["gripper"] = asyncio.create_task(
                    asyncio.wait_for(self._gripper.release(self.cfg.gripper_instance), self.cfg.command_timeout_s))
            elif waited > self.cfg.release_wait_s:
                raise _TrackingAbort(e_rel, "release", f"did not settle within {self.cfg.release_tolerance_m * 100:.0f} cm "
                                                       f"of the release point in {self.cfg.release_wait_s:.0f} s "
                                                       f"(off by {e_rel:.3f} m): aborted and climbed")

        def finished(t: float) -> bool:
            return released() and mission_time(t) >= m.duration_s

        try:
            await self._stream(profile, finished, period, on_tick)
        except _AbortRequested as a:
            return await self._abort_flight(self.cfg.abort_action, VehicleStatus.ABORTED, f"aborted: {a.reason}")
        except _TrackingAbort as e:
            return await self._abort_flight("climb", VehicleStatus.TRACKING_ERROR, e.message)
        g = st["gripper"]
        if g is not None:
            try:
                await g
            except Exception as e:  # noqa: BLE001 - GripperError or our timeout
                return VehicleStatus.GRIPPER_FAILED, f"gripper release command failed ({e!r}); retracted and holding"
        return VehicleStatus.DONE, "placed: released at the planned point and retracted"

    async def _abort_flight(self, action: str, status: VehicleStatus, msg: str) -> tuple[VehicleStatus, str]:
        self._aborting = True
        self._phase("abort", f"{action}: {msg}")
        period = 1.0 / self.cfg.setpoint_rate_hz
        p_now = self.p_body_world.copy() if self.p_body_world is not None else self._stream_sp[0]
        if action == "climb":
            z_safe_body = frames.gripper_to_body([0, 0, self.cfg.safe_z_world], self.cfg.p_body_gripper)[2]
            p_top = np.array([p_now[0], p_now[1], max(p_now[2], z_safe_body)])
            if self.cfg.geofence.outside(p_top).any():
                p_top[2] = min(p_top[2], self.cfg.geofence.max_world[2])
            t, p, v = straight_move(p_now, p_top, self.cfg.move_speed_m_s, self.cfg.move_accel_m_s2)
        else:
            t, p, v = np.array([0.0, 0.5]), np.stack([p_now, p_now]), np.zeros((2, 3))

        def profile(tt: float):
            i = min(int(np.searchsorted(t, tt)), len(t) - 1)
            return p[i], v[i]

        await self._stream(profile, lambda tt: tt > t[-1] + 0.3, period)
        return status, msg


class _AbortRequested(Exception):
    def __init__(self, reason: str):
        self.reason = reason


class _TrackingAbort(Exception):
    def __init__(self, err_m: float, phase: str, why: str = ""):
        self.message = why or (f"tracking error {err_m:.3f} m during {phase} exceeded the bound: "
                               "aborted and climbed to the safe altitude")


def _tup(a) -> tuple[float, float, float]:
    return tuple(round(float(x), 4) for x in a)
