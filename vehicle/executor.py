"""Execute a placement plan on a PX4 vehicle through MAVSDK (offboard position + velocity setpoints).

Flight: [takeoff if landed] -> [straight move to the plan start if away from it] -> transit ->
vertical descent -> release the gripper -> vertical retract -> hold or land (execute_move: a move, held).

Nothing moves until `execute()` is called with a plan that passed the fence and speed checks:
construction does no I/O, `connect()` only listens, subscribes to telemetry and brings the pose
source up. The executor is the flight's sequence; its pieces each do one job: config.py,
  telemetry.py (state, position quality), pose/bringup.py (pose source, EKF2 parameters), mission.py
  (the flight as one path, checked before arming), mission_run.py + gates.py (what to stream each
  tick, the gates), streamer.py + setpoints.py (the setpoint thread, send path, the vehicle's echo),
  flight.py (one flight's state), result.py (what it reports), px4.py.

Safety behaviours (each has a test in tests/vehicle or tests/px4):
  * geofence + max speed checked on the whole mission before arming;
  * `abort()` at any moment: hold where it is, or climb to a safe altitude (config.abort_action);
  * no position for > stale_telemetry_s -> link_lost within a tick; the setpoint stream is torn
    down so nothing resumes on its own when the link comes back;
  * tracking error above tracking_error_max_m during descent -> abort and climb;
  * offboard refused / arming denied / command timeout / vehicle leaving offboard -> a clear
    status, the vehicle left holding (or disarmed on the ground if it never left it);
  * position quality: the estimate's covariance sets the settle / release gates, and a vehicle
    whose estimate cannot support the placement tolerance is refused before arming;
  * the setpoint stream is verified at the vehicle: a stall is detected within stall_detect_s and
    the vehicle is put in Hold (`setpoint_stall`);
  * the gripper command goes through vehicle/link.py (IN_PROGRESS, then ACCEPTED / DENIED /
    timeout), the vehicle holding at the release point until it is accepted.
"""
from __future__ import annotations

import asyncio
import time
from typing import AsyncIterator

import numpy as np

from pipeline.trajectory import Trajectory

from . import frames, px4
from .config import DEFAULT_URL, ExecutorConfig  # noqa: F401 - re-exported: `from vehicle.executor import ...`
from .events import Event, EventBus, GatesEvent, GripperEvent, OutcomeEvent, PhaseEvent, PositionQualityEvent
from .flight import AbortRequested, Flight, FlightStop, SetpointStall, TrackingAbort
from .link import MavLink
from .mission import Mission, build_mission, straight_move
from .mission_run import MissionRun
from .move import move_mission
from .pose.bringup import PoseSourceBringup
from .quality import Gates, check_quality, derive_gates
from .result import ExecutionResult, flight_result, interval_stats, segmented_interval_stats  # noqa: F401 - re-exported
from .safety import VehicleError, check_fence, check_speed
from .setpoints import OffboardSetpoints, SendWrapper
from .status import VehicleStatus
from .stream_loop import FlightWatch, stream
from .streamer import SetpointStreamer, raise_thread_priority
from .telemetry import Telemetry


def _from_telemetry(name: str) -> property:
    return property(lambda self: getattr(self.telemetry, name), doc=f"latest {name} from the vehicle's telemetry")


class Executor:
    """`wrap_send` wraps the setpoint send path (tests: a send that stalls); production passes none."""

    def __init__(self, config: ExecutorConfig | None = None, *, wrap_send: SendWrapper | None = None):
        if config is None:
            from .profile import executor_config  # the built-in profile (= the dataclass defaults)
            config = executor_config()
        self.cfg = config
        self.bus = EventBus()
        self.telemetry = Telemetry(self.cfg, self.bus)
        self._wrap_send = wrap_send
        self._mavsdk = None
        self._system = None
        self._action = None
        self._tasks: list[asyncio.Task] = []
        self.link: MavLink | None = None
        self.pose_source = None
        self.reboot_required: list[str] = []  # boot-time parameters set this session (take effect at reboot)
        self.home_shift_ned: np.ndarray | None = None
        # home (the local NED origin as configured) is where the vehicle rests on the ground
        self._ground_z_world = float(frames.ned_to_world([0.0, 0.0, 0.0], self.cfg.T_world_home)[2])
        self._flight: Flight | None = None    # the current (or last) flight; made by execute()
        self._watch = FlightWatch(self.cfg, self.telemetry, self.bus, self._phase, self._teardown_stream)

    p_body_world = _from_telemetry("p_body_world")
    v_world = _from_telemetry("v_world")
    t_position_s = _from_telemetry("t_position_s")
    armed = _from_telemetry("armed")
    flight_mode = _from_telemetry("flight_mode")
    landed_state = _from_telemetry("landed_state")
    health = _from_telemetry("health")
    link_ok = _from_telemetry("link_ok")
    quality = _from_telemetry("quality")

    # ------------------------------------------------------------------ public
    @property
    def phases(self) -> list[str]:
        """The phases the current (or last) flight went through, in order."""
        return list(self._flight.phases) if self._flight is not None else []

    @property
    def streamer(self) -> SetpointStreamer | None:
        """The current (or last) flight's setpoint thread (its diagnostics: priority, wake lateness)."""
        return self._flight.streamer if self._flight is not None else None

    def events(self) -> AsyncIterator[Event]:
        return self.bus.subscribe()

    def abort(self, reason: str = "operator abort") -> None:
        """Request an abort of the flight in progress; the stream loop acts on it at its next tick
        (<= 1/rate s). Outside a flight there is nothing to abort (execute() starts afresh)."""
        if self._flight is not None:
            self._flight.abort_reason = reason

    async def connect(self) -> None:
        """Listen on the URL, wait for the autopilot and start telemetry. Sends no command."""
        from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
        from mavsdk.asyncio.plugins.action import ActionAsync
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

        self.bus.publish(PhaseEvent(phase="connect", detail=self.cfg.connection_url))
        if self.cfg.realtime_stream:
            raise_thread_priority()  # MAVSDK's threads, made next, inherit it (see streamer.raise_thread_priority)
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
        self._action = ActionAsync(system)
        self.link = MavLink(system, target_system=await system.get_system_id())
        self.link.watch("ODOMETRY", self.telemetry.on_odometry)
        self.link.watch("ESTIMATOR_STATUS", self.telemetry.on_estimator_status)
        self.link.watch("POSITION_TARGET_LOCAL_NED", self._on_setpoint_echo)
        self._tasks += [asyncio.create_task(c) for c in self.telemetry.watchers(TelemetryAsync(system))]
        self.telemetry.link_ok = True
        for name, hz in (("ODOMETRY", 10.0), ("ESTIMATOR_STATUS", 1.0), ("POSITION_TARGET_LOCAL_NED", self.cfg.echo_rate_hz)):
            await self.link.set_message_interval(name, hz)
        bringup = PoseSourceBringup(self.cfg, self.bus, self.telemetry)
        try:
            await bringup.run(system, self.link)
        finally:
            self.pose_source, self.reboot_required = bringup.source, bringup.reboot_required
            self.home_shift_ned = bringup.home_shift_ned

    def _on_setpoint_echo(self, f: dict) -> None:
        fl = self._flight
        if fl is None or fl.streamer is None or self.flight_mode != "OFFBOARD":
            return
        fl.echo.on_message(f, fl.phase)

    async def close(self) -> None:
        for t in self._tasks:
            t.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        self._tasks.clear()
        if self._flight is not None:
            self._teardown_stream(self._flight)
        if self.pose_source is not None:
            await self.pose_source.stop()
            self.pose_source = None
        if self.link is not None:
            await self.link.close()
            self.link = None
        self.bus.close()
        if self._mavsdk is not None:
            self._mavsdk.destroy()
            self._mavsdk = None

    async def __aenter__(self) -> "Executor":
        return self

    async def __aexit__(self, *exc) -> None:
        await self.close()

    def _position_fresh(self) -> bool:
        return self.telemetry.position_fresh()

    # ------------------------------------------------------------------ checks
    def check_plan(self, plan: Trajectory) -> None:
        """Fence + speed on the plan alone (no vehicle state needed). Raises VehicleError."""
        p_body = frames.gripper_to_body(plan.p_world, self.cfg.p_body_gripper)
        check_fence(plan.p_world, self.cfg.geofence, "the plan (gripper)", plan.t_s)
        check_fence(p_body, self.cfg.geofence, "the plan (vehicle body)", plan.t_s)
        check_speed(plan.t_s, plan.p_world, plan.v_world, self.cfg.max_speed_m_s, "the plan")

    def gates(self) -> Gates:
        """The settle / release gates for the vehicle's current position quality (the configured
        ones before any covariance is known). Shown in the plan check's output."""
        c = self.cfg
        return derive_gates(self.quality, approach_tolerance_m=c.approach_tolerance_m,
                            approach_max_speed_m_s=c.approach_max_speed_m_s, release_tolerance_m=c.release_tolerance_m,
                            release_max_speed_m_s=c.release_max_speed_m_s, placement_tolerance_m=c.placement_tolerance_m,
                            k_sigma=c.gate_sigma_k)

    async def _check_position_quality(self, fl: Flight) -> Gates:
        t_end = time.monotonic() + self.cfg.quality_wait_s
        while self.quality is None and time.monotonic() < t_end:
            await asyncio.sleep(0.05)
        g = self.gates()
        q = self.quality
        if q is not None:
            self.bus.publish(PositionQualityEvent(sigma_xy_m=round(q.sigma_xy_m, 4), sigma_z_m=round(q.sigma_z_m, 4),
                                                  source=q.source))
        self.bus.publish(GatesEvent(gates=g.to_dict()))
        fl.gates = g
        if self.cfg.require_position_quality:
            check_quality(g, self.cfg.pose_source)
        return g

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
        c = self.cfg

        def build(p_start, landed):
            return build_mission(plan, p_start, landed, p_body_gripper=c.p_body_gripper, start_tolerance_m=c.start_tolerance_m,
                                 move_speed_m_s=c.move_speed_m_s, move_accel_m_s2=c.move_accel_m_s2,
                                 transit_speed_max_m_s=c.transit_speed_max_m_s)
        ok = isinstance(plan, Trajectory)
        return await self._execute(build, plan if ok else None, None if ok else VehicleError(
            VehicleStatus.INVALID_PLAN, "execute() needs a pipeline.trajectory.Trajectory"))

    def move_mission(self, p_to_body_world, yaw_world_deg=None, p_from_body_world=None, landed=False) -> Mission:
        """The body to a viewpoint (vehicle/move.py) from where it is (or p_from), checked; raises VehicleError."""
        c, y = self.cfg, self.telemetry.yaw_ned_deg
        m = move_mission(self.p_body_world if p_from_body_world is None else p_from_body_world, p_to_body_world, landed,
                         p_body_gripper=c.p_body_gripper, yaw_to_world_deg=yaw_world_deg, move_speed_m_s=c.move_speed_m_s,
                         yaw_from_world_deg=None if y is None else frames.yaw_ned_to_world_deg(y, c.T_world_home))
        self.check_mission(m)
        return m

    async def execute_move(self, p_to_body_world, yaw_world_deg: float | None = None) -> ExecutionResult:
        """Fly the body to a viewpoint and hold there (no release). Never raises for a vehicle-side failure."""
        return await self._execute(lambda p, landed: self.move_mission(p_to_body_world, yaw_world_deg, p, landed), None, None)

    async def _execute(self, build, plan: Trajectory | None, refused: VehicleError | None) -> ExecutionResult:
        fl = self._flight = Flight(self.cfg.stall_detect_s)
        try:
            if refused is not None:
                raise refused
            if plan is not None:
                self.check_plan(plan)
            if self._system is None:
                raise VehicleError(VehicleStatus.NOT_CONNECTED, "not connected: call connect() first")
            status, msg = await self._fly(fl, build)
        except VehicleError as e:
            status, msg = e.vehicle_status, e.message
        except FlightStop as e:
            status, msg = e.status, e.message
        res = flight_result(status, msg, fl, plan, time.monotonic() - fl.t0_s,
                            quality=self.quality, pose_source=self.pose_source, reboot_required=self.reboot_required)
        self.bus.publish(OutcomeEvent(status=str(res.status), message=res.message))
        return res

    def _phase(self, name: str, detail: str = "") -> None:
        fl = self._flight
        if fl.phase != name:
            fl.phases.append(name)
            self.bus.publish(PhaseEvent(phase=name, detail=detail))

    async def _cmd(self, coro, what: str, timeout_status=VehicleStatus.TIMEOUT):
        """Await a MAVSDK command with our own timeout on top of MAVSDK's retries."""
        try:
            return await asyncio.wait_for(coro, self.cfg.command_timeout_s)
        except asyncio.TimeoutError:
            raise FlightStop(timeout_status, f"{what}: no answer from the vehicle within {self.cfg.command_timeout_s:.0f} s") from None

    async def _wait_position(self, timeout_s: float) -> None:
        t_end = time.monotonic() + timeout_s
        while not self._position_fresh():
            if time.monotonic() > t_end:
                raise FlightStop(VehicleStatus.NOT_HEALTHY, f"no local position from the vehicle within {timeout_s:.0f} s")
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
                raise FlightStop(VehicleStatus.NOT_HEALTHY, f"vehicle not ready to arm after {self.cfg.health_timeout_s:.0f} s "
                                                            f"({why}); check pre-arm messages on the vehicle")
            await asyncio.sleep(0.1)

    async def _retry_refused(self, call, error_type, what: str, refused: VehicleStatus, message: str,
                             confirmed=None) -> None:
        """Send call() until the vehicle accepts it (and confirmed() says it took effect), for up to
        arm_retry_s: PX4 refuses arming and mode changes for a moment after EKF2 reset. A timeout, or a
        refusal past that, stops the flight with `message` (its {} is the vehicle's result)."""
        t_end = time.monotonic() + self.cfg.arm_retry_s
        while True:
            try:
                await self._cmd(call(), what)
            except error_type as e:
                if e.result.name != "TIMEOUT" and time.monotonic() < t_end:
                    await asyncio.sleep(0.5)
                    continue
                st = VehicleStatus.TIMEOUT if e.result.name == "TIMEOUT" else refused
                raise FlightStop(st, message.format(e.result.name)) from None
            if confirmed is None or await confirmed() or time.monotonic() >= t_end:
                return

    async def _fly(self, fl: Flight, build) -> tuple[VehicleStatus, str]:
        from mavsdk.asyncio.plugins.action import ActionError

        mission = await self._prepare(fl, build)
        await self._start_offboard(fl, mission)
        try:
            status, msg = await self._run_mission(fl, mission)
        except FlightStop as e:
            status, msg = e.status, e.message
        if status == VehicleStatus.LINK_LOST:
            return status, msg  # nothing to command: the stream is already torn down
        if status == VehicleStatus.DONE and self.cfg.end_action == "land" and mission.kind != "move":
            self._phase("land")
            try:
                await self._cmd(self._action.land(), "land")
            except (ActionError, FlightStop) as e:
                return VehicleStatus.TIMEOUT, f"placement done but land failed: {e}"
            self._teardown_stream(fl)
            return status, msg
        await self._leave_holding(fl, on_ground=False)
        return status, msg

    async def _prepare(self, fl: Flight, build) -> Mission:
        """The mission from the vehicle's state, checked (fence, speed, position quality, health)
        before anything is armed."""
        await self._wait_position(min(self.cfg.health_timeout_s, 3.0))
        t_end = time.monotonic() + 2.0
        while (self.armed is None or self.landed_state is None) and time.monotonic() < t_end:
            await asyncio.sleep(0.05)  # armed / landed state arrive with the first heartbeats
        landed = not self.armed or self.landed_state in ("ON_GROUND",)
        p_start = self.p_body_world.copy()
        if landed:
            # On the ground the body is at home height by definition; what the estimate says there
            # is its drift (PX4 SIH's GPS-grade EKF: +-0.1-0.45 m). The plan is checked, not the noise.
            p_start[2] = self._ground_z_world
        mission = build(p_start, landed)
        self.check_mission(mission)  # everything we will command, before anything is armed
        await self._check_position_quality(fl)  # refuses a vehicle that cannot place this finely
        if not self.armed:
            await self._wait_healthy()
        return mission

    async def _start_offboard(self, fl: Flight, mission: Mission) -> None:
        """Setpoints streaming, armed, in offboard; on failure the vehicle is left as safe as it was."""
        from mavsdk.asyncio.plugins.action import ActionError
        from mavsdk.asyncio.plugins.offboard import OffboardError

        fl.offboard = OffboardSetpoints(self._system, self.cfg)
        send = fl.offboard.send if self._wrap_send is None else self._wrap_send(fl.offboard.send)
        # PX4 rule: setpoints must already stream before offboard starts; the streamer sends the
        # first one synchronously in start() and keeps sending it while arm/offboard are in flight.
        p0 = mission.sample(0.0)[0]
        fl.streamer = SetpointStreamer(send, self.cfg.setpoint_rate_hz, p0, realtime=self.cfg.realtime_stream,
                                       spin_s=self.cfg.stream_spin_s).start()
        fl.last_setpoint = (p0, np.zeros(3))
        try:
            if not self.armed:
                self._phase("arm")
                # PX4 denies arming for a moment after EKF2 changed its aiding ("Resolve system health
                # failures first") while the health telemetry already reads armable
                await self._retry_refused(self._action.arm, ActionError, "arm", VehicleStatus.ARMING_DENIED,
                                          "arming refused by the vehicle ({}): check its pre-arm messages")
                fl.armed_by_us = True
            self._phase("offboard")

            async def in_offboard() -> bool:
                # PX4 acks the mode change and may still refuse it a moment later; believe the mode
                t_mode_end = time.monotonic() + 1.5
                while self.flight_mode != "OFFBOARD" and time.monotonic() < t_mode_end:
                    await asyncio.sleep(0.05)
                return self.flight_mode == "OFFBOARD"
            # like arming: refused for a moment after EKF2 reset onto a new aiding source ("Switching to
            # Offboard is currently not available")
            await self._retry_refused(fl.offboard.plugin.start, OffboardError, "offboard start",
                                      VehicleStatus.OFFBOARD_REFUSED,
                                      "the vehicle refused offboard mode ({}); it stays as it was", confirmed=in_offboard)
        except FlightStop:
            await self._leave_holding(fl, on_ground=True)
            raise

    def _teardown_stream(self, fl: Flight) -> None:
        """Stop MAVSDK's own setpoint resending too, so nothing flows if the link comes back."""
        if fl.streamer is not None:
            fl.streamer.stop()
        if fl.offboard is not None:
            fl.offboard.destroy()
            fl.offboard = None

    async def _leave_holding(self, fl: Flight, on_ground: bool) -> None:
        """Leave offboard for PX4 Hold (or disarm if we armed it and it never left the ground)."""
        try:
            if on_ground and fl.armed_by_us and not fl.left_ground:
                self._teardown_stream(fl)
                await asyncio.wait_for(self._action.disarm(), self.cfg.command_timeout_s)
                return
            self._phase("hold")
            if fl.offboard is not None and self.flight_mode == "OFFBOARD":
                await asyncio.wait_for(fl.offboard.plugin.stop(), self.cfg.command_timeout_s)
            elif self.flight_mode != "HOLD" and not on_ground:
                await asyncio.wait_for(self._action.hold(), self.cfg.command_timeout_s)
            t_end = time.monotonic() + 2.0
            while self.flight_mode == "OFFBOARD" and time.monotonic() < t_end:
                await asyncio.sleep(0.05)  # the mode shows in the next heartbeat
        except Exception:  # noqa: BLE001 - best effort; PX4's own failsafe takes over when offboard stops
            pass
        finally:
            self._teardown_stream(fl)

    async def _stream(self, fl: Flight, profile, until, period_s: float, on_tick=None) -> None:
        await stream(fl, self._watch, profile, until, period_s, on_tick)

    # ------------------------------------------------------------------ the mission and its endings
    async def _run_mission(self, fl: Flight, m: Mission) -> tuple[VehicleStatus, str]:
        fl.t_offboard_s = time.monotonic()
        fl.left_ground = True
        run = MissionRun(m, self.cfg, fl.gates or self.gates(), self.telemetry, self.bus, fl, self._phase,
                         self._gripper_release)
        move = m.kind == "move"
        try:
            await self._stream(fl, run.profile, run.finished, run.period_s, run.on_tick)
        except AbortRequested as a:
            return await self._abort_flight(fl, "hold" if move else self.cfg.abort_action, VehicleStatus.ABORTED,
                                            f"aborted: {a.reason}")
        except TrackingAbort as e:  # a GateTimeout too; a move stops where it is
            return await self._abort_flight(fl, "hold" if move else "climb", VehicleStatus.TRACKING_ERROR, e.message)
        except SetpointStall as e:
            return await self._on_stall(fl, e)
        finally:
            run.cancel_gripper()
        if move:
            return VehicleStatus.DONE, "moved: settled at the target and holding there"
        if run.gripper_error is not None:
            return VehicleStatus.GRIPPER_FAILED, f"gripper release command failed ({run.gripper_error}); retracted and holding"
        return VehicleStatus.DONE, "placed: released at the planned point (the vehicle accepted the gripper command) and retracted"

    async def _gripper_release(self):
        """DO_GRIPPER through our own ack handling (vehicle/link.py): IN_PROGRESS, then ACCEPTED."""
        out = await self.link.command_long(px4.MAV_CMD_DO_GRIPPER, (self.cfg.gripper_instance, px4.GRIPPER_ACTION_RELEASE),
                                           timeout_s=self.cfg.gripper_timeout_s)
        if out.t_in_progress_s is not None:
            self.bus.publish(GripperEvent(state="in_progress", detail=f"after {out.t_in_progress_s - out.t_sent_s:.2f} s"))
        return out

    async def _on_stall(self, fl: Flight, e: SetpointStall) -> tuple[VehicleStatus, str]:
        """Our setpoints stopped arriving. Put the vehicle in Hold through a second path (a raw
        DO_SET_MODE), tear the stream down; PX4's own offboard-loss failsafe is the backstop."""
        self._phase("hold", "setpoint stall")
        self._teardown_stream(fl)
        how = "PX4's offboard-loss failsafe (COM_OF_LOSS_T)"
        try:
            await self.link.command_long(px4.MAV_CMD_DO_SET_MODE, px4.set_mode_params(px4.HOLD), timeout_s=2.0)
            how = "a Hold command"
        except Exception:  # noqa: BLE001 - the link itself may be what failed
            pass
        return VehicleStatus.SETPOINT_STALL, (
            f"setpoint stall during {e.phase}: the vehicle saw no new setpoint for {e.age_s:.2f} s while the executor made "
            f"{e.sent} send calls; stopped and left holding via {how}. Nothing resumes on its own")

    async def _abort_flight(self, fl: Flight, action: str, status: VehicleStatus, msg: str) -> tuple[VehicleStatus, str]:
        fl.aborting = True
        self._phase("abort", f"{action}: {msg}")
        period = 1.0 / self.cfg.setpoint_rate_hz
        p_now = self.p_body_world.copy() if self.p_body_world is not None else fl.last_setpoint[0]
        if action == "climb":
            z_safe_body = frames.gripper_to_body([0, 0, self.cfg.safe_z_world], self.cfg.p_body_gripper)[2]
            p_top = np.array([p_now[0], p_now[1], max(p_now[2], z_safe_body)])
            if self.cfg.geofence.outside(p_top).any():
                p_top[2] = min(p_top[2], self.cfg.geofence.max_world[2])
            t, p, v = straight_move(p_now, p_top, self.cfg.move_speed_m_s, self.cfg.move_accel_m_s2)
        else:  # stop where it is and hand over to PX4 Hold (which holds there too) at once
            t, p, v = np.array([0.0, 0.1]), np.stack([p_now, p_now]), np.zeros((2, 3))

        def profile(tt: float):
            i = min(int(np.searchsorted(t, tt)), len(t) - 1)
            return p[i], v[i]

        await self._stream(fl, profile, lambda tt: tt > t[-1] + (0.3 if action == "climb" else 0.1), period)
        return status, msg

