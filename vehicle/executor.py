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
    status, the vehicle left holding (or disarmed on the ground if it never left it);
  * position quality: the estimate's covariance (ODOMETRY) sets the settle / release gates, and a
    vehicle whose estimate cannot support the placement tolerance is refused before arming;
  * the setpoint stream is verified at the vehicle (PX4 echoes what it tracks in
    POSITION_TARGET_LOCAL_NED; each setpoint carries a sequence code in its yaw): a stall is
    detected within stall_detect_s and the vehicle is put in Hold (`setpoint_stall`);
  * the gripper command goes through vehicle/link.py (IN_PROGRESS, then ACCEPTED / DENIED /
    timeout), the vehicle holding at the release point until it is accepted.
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
from .events import (ArmedEvent, BatteryEvent, Event, EventBus, FlightModeEvent, GatesEvent, GripperEvent, LinkEvent,
                     OutcomeEvent, PhaseEvent, PositionEvent, PositionQualityEvent, ReleaseEvent, SetpointRateEvent,
                     SetpointStallEvent, TrackingErrorEvent, VelocityEvent)
from .link import GRIPPER_ACTION_RELEASE, MAV_CMD_DO_GRIPPER, MavLink
from .quality import Gates, PositionQuality, derive_gates
from .hold import Dwell, HoldTrim, WindowedVelocity, descent_tracking_error_m
from .mission import Mission, build_mission, straight_move
from .safety import Geofence, VehicleError, check_fence, check_speed
from .status import VehicleStatus
from .streamer import SetpointStreamer, YAW_CODE_STEP_DEG, YAW_CODES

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
    transit_speed_max_m_s: float | None = 0.5  # the plan's transit is slowed to this (PX4 on SIH overshoots
                                               # the approach pose by 20-30 cm after a 1 m/s transit)
    stale_telemetry_s: float = 0.8      # no position for this long = link lost (reported < 1 s)
    tracking_error_max_m: float = 0.15  # during descent and release
    approach_tolerance_m: float = 0.05  # settled at the approach pose before descending...
    approach_max_speed_m_s: float = 0.1
    settle_wait_s: float = 6.0          # ...or abort + climb after this long
    release_tolerance_m: float = 0.01   # gripper within this of the release point...
    release_max_speed_m_s: float = 0.05  # ...and slower than this (mean velocity over release_speed_window_s)...
    release_speed_window_s: float = 0.25
    release_dwell_s: float = 0.3        # ...both held unbroken this long (settled, not swinging through it)
    release_wait_s: float = 4.0         # give up (abort + climb) if it never settles there
    # send the plan's acceleration with each setpoint (SET_POSITION_TARGET_LOCAL_NED's afx..afz) so the
    # autopilot decelerates with the profile, not after it. Off: on PX4 SIH it cut the descent's lag, but
    # the vehicle then sagged through the release point and released no closer (docs/vehicle.md)
    acceleration_feedforward: bool = False
    # the autopilot's position loop can leave a steady offset of a few cm at a hold (PX4 on SIH: 1.5-3 cm
    # in z over the 4 s release wait); at the release hold the executor trims its setpoint by a slow
    # integral of the measured error while the vehicle is still, bounded per axis (0 disables)
    hold_trim_gain_per_s: float = 0.2
    hold_trim_max_m: float = 0.05
    gripper_instance: int = 1
    abort_action: str = "hold"          # "hold" | "climb"
    safe_z_world: float = 2.0           # gripper altitude an abort climbs to (never lower than now)
    end_action: str = "hold"            # "hold" | "land"
    telemetry_event_rate_hz: float = 10.0
    realtime_stream: bool = True        # ask for SCHED_FIFO for the setpoint thread (falls back quietly)
    stream_spin_s: float = 0.005        # yield-spin this long before each send deadline (VM wake-up latency)
    # --- position quality (the estimate's 1-sigma from ODOMETRY's covariance) and the gates from it
    placement_tolerance_m: float = 0.03  # how close to the plan the object must be released
    gate_sigma_k: float = 2.0           # gates are at least k sigma; release gate + k sigma <= tolerance
    require_position_quality: bool = True  # refuse before arming when the estimate cannot support it
    quality_wait_s: float = 3.0         # how long to wait for the first covariance report
    # --- external positioning (vehicle/pose): "vehicle" = the autopilot's own estimate, send nothing
    pose_source: str = "vehicle"
    pose_source_options: dict = field(default_factory=dict)
    set_ekf2_params: bool = True        # set the source's EKF2 parameters on connect
    # --- the setpoint stream verified at the vehicle (POSITION_TARGET_LOCAL_NED echo)
    verify_setpoints: bool = True
    stall_detect_s: float = 0.5         # no new setpoint seen at the vehicle this long = stall
    # POSITION_TARGET_LOCAL_NED rate asked for: PX4 sends a new one per position-controller cycle at
    # most once per interval; on SIH the controller runs every 8 ms, so 100 Hz (10 ms) gave every
    # other cycle (16 ms: a 50 ms interval read 48 or 64 ms); 250 Hz gives every cycle (8 ms)
    echo_rate_hz: float = 250.0
    # --- takeoff (PX4 ramps thrust for MPC_TKO_RAMP_T before leaving the ground)
    liftoff_height_m: float = 0.15      # airborne once this far above the ground...
    liftoff_wait_s: float = 10.0        # ...within this long of the takeoff start, else abort
    tracking_max_age_s: float = 0.25    # tracking checks and gates only act on positions this fresh
    gripper_timeout_s: float = 5.0      # for the final ack after IN_PROGRESS
    arm_retry_s: float = 5.0            # keep asking while arming is denied (transient health failures)

    def __post_init__(self) -> None:
        if self.abort_action not in ("hold", "climb"):
            raise ValueError(f"abort_action must be 'hold' or 'climb', got {self.abort_action!r}")
        if self.end_action not in ("hold", "land"):
            raise ValueError(f"end_action must be 'hold' or 'land', got {self.end_action!r}")
        if not (2.0 < self.setpoint_rate_hz <= 100.0):
            raise ValueError("setpoint_rate_hz must be in (2, 100]: PX4 leaves offboard below 2 Hz")
        if self.placement_tolerance_m <= 0 or self.gate_sigma_k <= 0:
            raise ValueError("placement_tolerance_m and gate_sigma_k must be positive")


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
    # where the rate figures come from: "vehicle" (the setpoints PX4 echoed, on its clock) or
    # "executor" (our send calls, when the vehicle echoes nothing); both sets are kept
    setpoint_measured_at: str = "executor"
    sent_rate_hz: float = 0.0
    sent_interval_p99_ms: float = 0.0
    sent_max_gap_ms: float = 0.0
    setpoints_seen_at_vehicle: int = 0
    release_t_s: float | None = None        # time.monotonic() when the vehicle accepted the release
    gripper: dict | None = None             # sent / in-progress / accepted times of the release command
    gates: dict | None = None
    position_quality: dict | None = None
    pose_source: dict | None = None
    vehicle_worst_gaps: list | None = None  # the largest intervals seen at the vehicle, with the phase
    reboot_required: list[str] = field(default_factory=list)  # boot-time parameters set now (next boot)

    @property
    def ok(self) -> bool:
        return self.status == VehicleStatus.DONE

    def to_json(self) -> dict[str, Any]:
        return {"status": str(self.status), "message": self.message, "release_p_world": self.release_p_world,
                "release_error_m": self.release_error_m, "setpoint_rate_hz": round(self.setpoint_rate_hz, 2),
                "setpoint_interval_p99_ms": round(self.setpoint_interval_p99_ms, 2),
                "max_gap_ms": round(self.max_gap_ms, 2), "setpoints_sent": self.setpoints_sent,
                "duration_s": round(self.duration_s, 3), "max_tracking_error_m": round(self.max_tracking_error_m, 4),
                "phases": self.phases, "setpoint_measured_at": self.setpoint_measured_at,
                "sent_rate_hz": round(self.sent_rate_hz, 2), "sent_interval_p99_ms": round(self.sent_interval_p99_ms, 2),
                "sent_max_gap_ms": round(self.sent_max_gap_ms, 2), "setpoints_seen_at_vehicle": self.setpoints_seen_at_vehicle,
                "release_t_s": self.release_t_s, "gripper": self.gripper, "gates": self.gates,
                "position_quality": self.position_quality, "pose_source": self.pose_source,
                "vehicle_worst_gaps": self.vehicle_worst_gaps, "reboot_required": self.reboot_required}


def interval_stats(t_s: list[float]) -> tuple[float, float, float]:
    """(rate_hz, p99 interval ms, max gap ms) of a list of send times."""
    if len(t_s) < 2:
        return 0.0, 0.0, 0.0
    t = np.asarray(t_s)
    d = np.diff(t)
    return float((len(t) - 1) / (t[-1] - t[0])), float(np.percentile(d, 99) * 1e3), float(d.max() * 1e3)


def segmented_interval_stats(t_s: list[float], breaks: list[int]) -> tuple[float, float, float]:
    """interval_stats over segments (a break index starts a new one; the gap across it is not an
    interval of the stream: the vehicle was tracking a setpoint of its own, e.g. its takeoff ramp)."""
    t = np.asarray(t_s, float)
    if len(t) < 2:
        return 0.0, 0.0, 0.0
    keep = np.ones(len(t) - 1, bool)
    for b in breaks:
        if 0 < b < len(t):
            keep[b - 1] = False
    d = np.diff(t)[keep]
    if not d.size:
        return 0.0, 0.0, 0.0
    return float(d.size / d.sum()), float(np.percentile(d, 99) * 1e3), float(d.max() * 1e3)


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
        self.link: MavLink | None = None
        self.pose_source = None
        self.reboot_required: list[str] = []  # boot-time parameters set this session (take effect at reboot)
        self.home_shift_ned: np.ndarray | None = None
        # home (the local NED origin as configured) is where the vehicle rests on the ground
        self._ground_z_world = float(frames.ned_to_world([0.0, 0.0, 0.0], self.cfg.T_world_home)[2])
        self.quality: PositionQuality | None = None
        self.t_quality_s = -math.inf
        # the vehicle's echo of our setpoints: (vehicle time_boot_ms, rx monotonic) per new code seen
        self._echo_code: int | None = None
        self._echo_t_ms: list[float] = []
        self._echo_phase: list[str] = []
        self._echo_rx_s = -math.inf
        self._echo_last_ms = 0.0
        self._echo_ours = self._echo_ours_before = False
        self._echo_breaks: list[int] = []
        self._echo_msgs = 0
        self._sp_stalled = False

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
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

        self.bus.publish(PhaseEvent(phase="connect", detail=self.cfg.connection_url))
        if self.cfg.realtime_stream:
            _raise_thread_priority()  # MAVSDK's threads, made next, inherit it (see _raise_thread_priority)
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
        self.link = MavLink(system, target_system=await system.get_system_id())
        self.link.watch("ODOMETRY", self._on_odometry)
        self.link.watch("ESTIMATOR_STATUS", self._on_estimator_status)
        self.link.watch("POSITION_TARGET_LOCAL_NED", self._on_setpoint_echo)
        for coro in (self._watch_position(), self._watch_armed(), self._watch_mode(), self._watch_landed(),
                     self._watch_battery(), self._watch_health()):
            self._tasks.append(asyncio.create_task(coro))
        self.link_ok = True
        for name, hz in (("ODOMETRY", 10.0), ("ESTIMATOR_STATUS", 1.0), ("POSITION_TARGET_LOCAL_NED", self.cfg.echo_rate_hz)):
            await self.link.set_message_interval(name, hz)
        await self._start_pose_source()

    async def _start_pose_source(self) -> None:
        from .pose import PoseSourceError, make
        try:
            src = make(self.cfg.pose_source, **self.cfg.pose_source_options)
        except (PoseSourceError, TypeError) as e:
            raise VehicleError(VehicleStatus.POSE_SOURCE_FAILED, str(e)) from None
        if not src.feeds_vehicle:
            self.pose_source = src
            return
        self.bus.publish(PhaseEvent(phase="pose_source", detail=src.name))
        # EKF2 first, then the poses: with GPS off and no other aiding when the first vision fix
        # arrives, EKF2 resets its position onto it; started the other way round it can keep its
        # GPS-era position and fuse vision with a bias state, centimetres off for many seconds
        try:
            await src.prepare(self._system, self.link)
            if self.cfg.set_ekf2_params and src.boot_params:
                self.reboot_required = await self._set_boot_params(src.boot_params)
                if self.reboot_required:
                    self.bus.publish(PhaseEvent(phase="pose_source", detail=(
                        f"set {', '.join(self.reboot_required)} on the vehicle: read at boot only - reboot the "
                        "autopilot before the next flight (this one flies with the old values)")))
            if self.cfg.set_ekf2_params and src.ekf2_params:
                await self._set_params(src.ekf2_params)
            await src.start(self._system, self.link)
        except PoseSourceError as e:
            await src.stop()
            raise VehicleError(VehicleStatus.POSE_SOURCE_FAILED, str(e)) from None
        self.pose_source = src
        await self._wait_estimate_follows(src)

    async def _set_boot_params(self, params: dict) -> list[str]:
        """Parameters the autopilot reads at boot: those not already at the wanted value are set (saved
        on the vehicle) and returned - they take effect at the next boot."""
        from mavsdk.asyncio.plugins.param import ParamAsync
        par = ParamAsync(self._system)
        changed = []
        try:
            for name, value in params.items():
                try:
                    get = par.get_param_int if isinstance(value, int) else par.get_param_float
                    now = await asyncio.wait_for(get(name), self.cfg.command_timeout_s)
                except Exception:  # noqa: BLE001 - unknown on this vehicle: set it below (or fail there)
                    now = None
                if now is not None and abs(float(now) - float(value)) < 1e-6:
                    continue
                changed.append(name)
        finally:
            par.destroy()
        if changed:
            await self._set_params({k: v for k, v in params.items() if k in changed})
        return changed

    async def _set_params(self, params: dict) -> None:
        from mavsdk.asyncio.plugins.param import ParamAsync
        par = ParamAsync(self._system)
        try:
            for name, value in params.items():
                try:
                    if isinstance(value, int):
                        await asyncio.wait_for(par.set_param_int(name, value), self.cfg.command_timeout_s)
                    else:
                        await asyncio.wait_for(par.set_param_float(name, float(value)), self.cfg.command_timeout_s)
                except Exception as e:  # noqa: BLE001 - ParamError / timeout
                    raise VehicleError(VehicleStatus.POSE_SOURCE_FAILED,
                                       f"could not set {name}={value} on the vehicle ({e}); set the pose source's EKF2 "
                                       "parameters by hand (docs/vehicle.md) and pass set_ekf2_params=False") from None
        finally:
            par.destroy()

    async def _wait_estimate_follows(self, src, timeout_s: float = 15.0, stable_s: float = 3.0) -> None:
        """After switching EKF2 to external vision, wait until its position follows the source (it
        resets onto it within a few seconds) and its covariance has come down to the source's noise,
        both for stable_s in a row (PX4's own velocity check wants a few seconds after the reset)."""
        align = getattr(src, "align", None)
        sigma_ok = 3.0 * getattr(src, "sigma_m", 0.003)  # EKF2 settles near 2x the source noise
        t_end = time.monotonic() + timeout_s
        t_good = None
        dz_hist: list[float] = []
        while time.monotonic() < t_end:
            await asyncio.sleep(0.1)
            good = self.p_body_world is not None and self._position_fresh()
            if good and align is not None:
                good = align(frames.world_to_ned(self.p_body_world, self.cfg.T_world_home))
                off = getattr(src, "misalignment_m", None)
                q = self.quality
                if not good and off is not None and q is not None and q.sigma_m <= sigma_ok and \
                        np.all(np.abs(off[:2]) < 0.05):
                    # EKF2 settled on the vision fix but its height origin differs (PX4 keeps the
                    # vision height as an altitude above its GPS-set origin, which can move by the GPS's
                    # vertical noise after the origin was read): a constant offset of the vehicle's
                    # local frame from the lab frame, taken into home
                    dz_hist.append(float(off[2]))
                    if len(dz_hist) >= 10 and max(dz_hist[-10:]) - min(dz_hist[-10:]) < 0.02:
                        self._shift_home_ned(np.array([0.0, 0.0, float(np.median(dz_hist[-10:]))]))
                        src.misalignment_m = None
                        return
                else:
                    dz_hist.clear()
            q = self.quality
            good = good and q is not None and time.monotonic() - self.t_quality_s < 1.0 and q.sigma_m <= sigma_ok
            if not good:
                t_good = None
            elif t_good is None:
                t_good = time.monotonic()
            elif time.monotonic() - t_good >= stable_s:
                return
        off = getattr(src, "misalignment_m", None)
        if off is not None and np.any(np.abs(off) >= 0.05):
            raise VehicleError(VehicleStatus.POSE_SOURCE_FAILED,
                               f"the vehicle's estimate does not follow the {src.name} pose source after {timeout_s:.0f} s "
                               f"(off by {np.round(off, 3).tolist()} m NED): check the EKF2 parameters (docs/vehicle.md) "
                               "and that the source's frame is the vehicle's local NED")
        # otherwise not fatal here: the quality check before arming decides, with the numbers in its message

    def _shift_home_ned(self, d_ned: np.ndarray) -> None:
        """The vehicle's local NED = lab NED + d_ned: move home by d so world positions stay lab ones."""
        T = np.array(self.cfg.T_world_home, float).copy()
        d_home_enu = np.array([d_ned[1], d_ned[0], -d_ned[2]])
        T[:3, 3] = T[:3, 3] - T[:3, :3] @ d_home_enu
        self.cfg.T_world_home = T
        self.home_shift_ned = d_ned
        self.bus.publish(PhaseEvent(phase="pose_source", detail=f"vehicle frame offset {np.round(d_ned, 3).tolist()} m "
                                                                "NED from the lab frame, taken into home"))

    def _on_odometry(self, f: dict) -> None:
        from .quality import quality_from_odometry
        q = quality_from_odometry(f.get("pose_covariance"))
        if q is not None:
            self._set_quality(q)

    def _on_estimator_status(self, f: dict) -> None:
        from .quality import quality_from_estimator_status
        if self.quality is not None and self.quality.source.startswith("ODOMETRY") and \
                time.monotonic() - self.t_quality_s < 1.0:
            return  # the covariance is the better source while it flows
        q = quality_from_estimator_status(f)
        if q is not None:
            self._set_quality(q)

    def _set_quality(self, q: PositionQuality) -> None:
        self.quality = q
        self.t_quality_s = time.monotonic()

    def _on_setpoint_echo(self, f: dict) -> None:
        """POSITION_TARGET_LOCAL_NED: the setpoint PX4 is tracking. A new yaw code = a new setpoint of ours."""
        self._echo_msgs += 1
        if self._streamer is None or self.flight_mode != "OFFBOARD":
            return
        self._echo_last_ms = float(f.get("time_boot_ms", 0.0))
        self._echo_ours_before = self._echo_ours
        self._echo_ours = False
        yaw = f.get("yaw")
        if yaw is None or not math.isfinite(yaw) or f.get("coordinate_frame") != 1:
            return
        code = int(round(math.degrees(yaw) / YAW_CODE_STEP_DEG))
        if not 0 <= code < YAW_CODES or abs(math.degrees(yaw) - code * YAW_CODE_STEP_DEG) > YAW_CODE_STEP_DEG / 4:
            return  # not one of ours: PX4 tracks a setpoint of its own (its takeoff ramp, a failsafe)
        if code != self._echo_code:
            if not self._echo_ours_before and self._echo_t_ms:
                self._echo_breaks.append(len(self._echo_t_ms))  # PX4 had its own setpoint in between
            self._echo_code = code
            self._echo_t_ms.append(float(f.get("time_boot_ms", 0.0)))
            self._echo_phase.append(self._phases[-1] if getattr(self, "_phases", None) else "")
            self._echo_rx_s = f["_t_rx_s"]
        self._echo_ours = True

    async def close(self) -> None:
        for t in self._tasks:
            t.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        self._tasks.clear()
        self._teardown_stream()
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

    def gates(self) -> Gates:
        """The settle / release gates for the vehicle's current position quality (the configured
        ones before any covariance is known). Shown in the plan check's output."""
        c = self.cfg
        return derive_gates(self.quality, approach_tolerance_m=c.approach_tolerance_m,
                            approach_max_speed_m_s=c.approach_max_speed_m_s, release_tolerance_m=c.release_tolerance_m,
                            release_max_speed_m_s=c.release_max_speed_m_s, placement_tolerance_m=c.placement_tolerance_m,
                            k_sigma=c.gate_sigma_k)

    async def _check_position_quality(self) -> Gates:
        from .quality import check_quality
        t_end = time.monotonic() + self.cfg.quality_wait_s
        while self.quality is None and time.monotonic() < t_end:
            await asyncio.sleep(0.05)
        g = self.gates()
        if self.quality is not None:
            q = self.quality
            self.bus.publish(PositionQualityEvent(sigma_xy_m=round(q.sigma_xy_m, 4), sigma_z_m=round(q.sigma_z_m, 4),
                                                  source=q.source))
        self.bus.publish(GatesEvent(gates=g.to_dict()))
        self._gates = g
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
        t0 = time.monotonic()
        self._abort_reason = None
        self._streamer: SetpointStreamer | None = None
        self._sends: list[float] = []
        self._phases: list[str] = []
        self._release_p: np.ndarray | None = None
        self._max_track = 0.0
        self._armed_by_us = False
        self._left_ground = False
        self._gates: Gates | None = None
        self._gripper_info: dict | None = None
        self._release_t: float | None = None
        self._echo_t_ms = []
        self._echo_phase: list[str] = []
        self._echo_breaks = []
        self._echo_last_ms = 0.0
        self._sp_stalled = False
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
                              max_tracking_error_m=self._max_track, phases=list(self._phases),
                              sent_rate_hz=rate, sent_interval_p99_ms=p99, sent_max_gap_ms=gap,
                              setpoints_seen_at_vehicle=len(self._echo_t_ms), release_t_s=self._release_t,
                              gripper=self._gripper_info, gates=self._gates.to_dict() if self._gates else None,
                              pose_source=self.pose_source.stats() if self.pose_source is not None else None,
                              reboot_required=list(self.reboot_required))
        if self.quality is not None:
            res.position_quality = {"sigma_xy_m": round(self.quality.sigma_xy_m, 4),
                                    "sigma_z_m": round(self.quality.sigma_z_m, 4), "source": self.quality.source}
        if len(self._echo_t_ms) >= 2:
            # the vehicle's own clock (time_boot_ms of the echo where a new setpoint first showed)
            # PX4's takeoff handling holds its setpoint while it ramps and lifts off: intervals that
            # end in the takeoff phase measure PX4, not the stream; they are left out (kept in
            # vehicle_worst_gaps)
            brk = sorted(set(self._echo_breaks) | {i for i, ph in enumerate(self._echo_phase) if ph == "takeoff"})
            v_rate, v_p99, v_gap = segmented_interval_stats([t / 1000.0 for t in self._echo_t_ms], brk)
            res.setpoint_rate_hz, res.setpoint_interval_p99_ms, res.max_gap_ms = v_rate, v_p99, v_gap
            res.setpoint_measured_at = "vehicle"
            d = np.diff(np.asarray(self._echo_t_ms, float))
            for b in self._echo_breaks:
                if 0 < b <= len(d):
                    d[b - 1] = 0.0
            worst = np.argsort(d)[::-1][:3]
            res.vehicle_worst_gaps = [{"gap_ms": round(float(d[i]), 1), "phase": self._echo_phase[i + 1]} for i in worst]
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
                raise _Stop(st, message.format(e.result.name)) from None
            if confirmed is None or await confirmed() or time.monotonic() >= t_end:
                return

    async def _fly(self, plan: Trajectory) -> tuple[VehicleStatus, str]:
        from mavsdk.asyncio.plugins.action import ActionError
        from mavsdk.asyncio.plugins.offboard import OffboardAsync, OffboardError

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
        mission = build_mission(plan, p_start, landed, p_body_gripper=self.cfg.p_body_gripper,
                                start_tolerance_m=self.cfg.start_tolerance_m, move_speed_m_s=self.cfg.move_speed_m_s,
                                move_accel_m_s2=self.cfg.move_accel_m_s2,
                                transit_speed_max_m_s=self.cfg.transit_speed_max_m_s)
        self.check_mission(mission)  # everything we will command, before anything is armed
        self._gates = await self._check_position_quality()  # refuses a vehicle that cannot place this finely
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
                # PX4 denies arming for a moment after EKF2 changed its aiding ("Resolve system health
                # failures first") while the health telemetry already reads armable
                await self._retry_refused(self._action.arm, ActionError, "arm", VehicleStatus.ARMING_DENIED,
                                          "arming refused by the vehicle ({}): check its pre-arm messages")
                self._armed_by_us = True
            self._phase("offboard")

            async def in_offboard() -> bool:
                # PX4 acks the mode change and may still refuse it a moment later; believe the mode
                t_mode_end = time.monotonic() + 1.5
                while self.flight_mode != "OFFBOARD" and time.monotonic() < t_mode_end:
                    await asyncio.sleep(0.05)
                return self.flight_mode == "OFFBOARD"
            # like arming: refused for a moment after EKF2 reset onto a new aiding source ("Switching to
            # Offboard is currently not available")
            await self._retry_refused(self._offboard.start, OffboardError, "offboard start", VehicleStatus.OFFBOARD_REFUSED,
                                      "the vehicle refused offboard mode ({}); it stays as it was", confirmed=in_offboard)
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

    def _send_sync(self, p_body_world: np.ndarray, v_world: np.ndarray, seq: int = 0,
                   a_world: np.ndarray | None = None) -> None:
        """Runs on the streamer thread: world body setpoint -> PX4 local NED -> MAVSDK. The yaw carries
        the sequence code the vehicle's echo is checked against (streamer.YAW_CODES)."""
        from mavsdk.asyncio.plugins.offboard import AccelerationNed, PositionNedYaw, VelocityNedYaw
        off = self._offboard
        if off is None or self._stall_stream:
            return  # _stall_stream: test hook for the failure seen on PX4 - calls "succeed", nothing arrives
        n, e, d = (float(x) for x in frames.world_to_ned(p_body_world, self.cfg.T_world_home))
        vn, ve, vd = (float(x) for x in frames.vel_world_to_ned(v_world, self.cfg.T_world_home))
        # the synchronous plugin under the async wrapper: same MAVSDK instance that start() checks
        yaw_deg = (seq % YAW_CODES) * YAW_CODE_STEP_DEG
        if a_world is None:
            off._plugin.set_position_velocity_ned(PositionNedYaw(n, e, d, yaw_deg), VelocityNedYaw(vn, ve, vd, 0.0))
            return
        an, ae, ad = (float(x) for x in frames.vel_world_to_ned(a_world, self.cfg.T_world_home))
        off._plugin.set_position_velocity_acceleration_ned(PositionNedYaw(n, e, d, yaw_deg), VelocityNedYaw(vn, ve, vd, 0.0),
                                                           AccelerationNed(an, ae, ad))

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
            self._check_stall(now)
            if self.flight_mode is not None and self.flight_mode != "OFFBOARD" and now - self._offboard_t0 > 1.0:
                self._teardown_stream()
                raise _Stop(VehicleStatus.OFFBOARD_LOST,
                            f"the vehicle left offboard (now {self.flight_mode}): failsafe or pilot takeover; "
                            "not fighting it, leaving it holding")
            t = now - t0
            if until(t):
                return
            p, v, *a = profile(t)  # a profile may add an acceleration feed-forward
            self._stream_sp = (p, v)
            if on_tick is not None:
                on_tick(t, p)
            if self._streamer is not None:
                self._streamer.set_target(p, v, a[0] if a else None)
            if now - last_rate_pub >= 1.0 and len(self._sends) > 2:
                last_rate_pub = now
                if len(self._echo_t_ms) > 2:
                    t_v = self._echo_t_ms[-1]
                    rate, _, gap = interval_stats([t / 1000.0 for t in self._echo_t_ms if t >= t_v - 1000.0])
                    self.bus.publish(SetpointRateEvent(rate_hz=round(rate, 2), max_gap_ms=round(gap, 1), at="vehicle"))
                else:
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

    def _check_stall(self, now: float) -> None:
        """The vehicle echoes the setpoint it tracks; once it has echoed ours, a code that stops
        changing for stall_detect_s means our setpoints no longer arrive (whatever our send calls say)."""
        if not self.cfg.verify_setpoints or self._sp_stalled or not self._echo_t_ms:
            return
        if self.flight_mode != "OFFBOARD" or self._streamer is None:
            return
        # judged on the vehicle's clock: the echoes keep coming (50-100 Hz) with their time_boot_ms;
        # a stall is when they go on for stall_detect_s without a new code. A late event loop (a
        # loaded host) delays the echoes and this check alike, so it cannot fake a stall.
        age = (self._echo_last_ms - self._echo_t_ms[-1]) / 1000.0
        if age <= self.cfg.stall_detect_s or not self._echo_ours:
            return  # (while PX4 tracks its own setpoint - the takeoff ramp - ours cannot be judged)
        self._sp_stalled = True
        sent_recent = sum(1 for t in self._sends if t >= now - age)
        self.bus.publish(SetpointStallEvent(age_s=round(age, 3), detail=f"{sent_recent} sent meanwhile"))
        raise _StreamStall(age, sent_recent, self._phases[-1] if self._phases else "")

    async def _run_mission(self, m: Mission) -> tuple[VehicleStatus, str]:
        period = 1.0 / self.cfg.setpoint_rate_hz
        self._offboard_t0 = time.monotonic()
        self._aborting = False
        self._left_ground = True
        g = self._gates or self.gates()
        # Gates: the mission clock stops at a gate until its condition holds, then runs on shifted
        # by the wait. Takeoff: PX4 ramps thrust (MPC_TKO_RAMP_T) before the vehicle leaves the
        # ground, so the profile waits at a low point until it is airborne, and at the top until it
        # has the altitude. At the approach pose: settled before the descent starts (so descent
        # tracking error measures drift, not transit lag). At the release point: settled, then the
        # gripper command, then its final ACCEPTED ack (PX4: IN_PROGRESS at once, ACCEPTED ~1 s later).
        gates: list[dict] = []
        i_to = [i for i, ph in enumerate(m.phase) if ph == "takeoff"]
        if i_to:
            z0 = m.p_body_world[i_to[0], 2]
            i_lift = next((i for i in i_to if m.p_body_world[i, 2] - z0 >= 0.5), i_to[-1])
            gates.append({"name": "liftoff", "t": float(m.t_s[i_lift]), "wait": self.cfg.liftoff_wait_s})
            gates.append({"name": "takeoff_top", "t": float(m.t_s[i_to[-1]]), "wait": self.cfg.settle_wait_s})
        if m.t_descent_s is not None and m.t_descent_s < m.t_release_s:
            gates.append({"name": "approach", "t": m.t_descent_s, "wait": self.cfg.settle_wait_s})
        gates.append({"name": "release", "t": m.t_release_s, "wait": self.cfg.release_wait_s})
        gates.append({"name": "gripper", "t": m.t_release_s, "wait": math.inf})
        frozen_label = {"liftoff": "takeoff", "takeoff_top": "takeoff", "approach": "settle", "release": "release",
                        "gripper": "release"}
        st = {"gate": 0, "shift": 0.0, "frozen_at": None, "gripper": None, "gripper_error": None,
              "phase": m.phase[0], "z_ground": float(m.p_body_world[0, 2]), "p_plan": None}
        trim = HoldTrim(self.cfg.hold_trim_gain_per_s, self.cfg.hold_trim_max_m)
        v_slow = WindowedVelocity(self.cfg.release_speed_window_s)
        dwell = Dwell(self.cfg.release_dwell_s)
        released = lambda: st["gate"] > len(gates) - 1  # noqa: E731 - the gripper gate passed

        def mission_time(t: float) -> float:
            tm = t - st["shift"]
            if st["gate"] < len(gates):
                tm = min(tm, gates[st["gate"]]["t"])
            return tm

        def profile(t: float):
            tm = mission_time(t)
            p, v, ph = m.sample(tm)
            st["p_plan"] = p
            frozen = st["gate"] < len(gates) and t - st["shift"] >= gates[st["gate"]]["t"]
            if frozen and st["frozen_at"] is None:
                st["frozen_at"] = t
            if frozen:
                st["phase"] = frozen_label[gates[st["gate"]]["name"]]
                return p + trim.trim_world, np.zeros(3), np.zeros(3) if self.cfg.acceleration_feedforward else None
            st["phase"] = ph
            a = m.acceleration(tm) if self.cfg.acceleration_feedforward else None
            return p + trim.trim_world, v, a

        def pass_gate(t: float) -> None:
            st["shift"] = t - gates[st["gate"]]["t"]
            st["gate"] += 1
            st["frozen_at"] = None
            # a gate at the same mission time (release -> gripper) is frozen at once
            if st["gate"] < len(gates) and gates[st["gate"]]["t"] <= t - st["shift"]:
                st["frozen_at"] = t

        def on_tick(t: float, p_cmd: np.ndarray) -> None:
            ph = st["phase"]
            self._phase(ph)
            if self.p_body_world is None or time.monotonic() - self.t_position_s > self.cfg.tracking_max_age_s:
                return  # never judge on stale telemetry (a link loss is the link check's business)
            p_sp = st["p_plan"] if st["p_plan"] is not None else p_cmd  # judged against the plan, not the trim
            d = self.p_body_world - p_sp
            err = float(np.linalg.norm(d))
            if ph in ("descent", "release"):
                err = descent_tracking_error_m(d)
            if st["frozen_at"] is not None and st["gate"] < len(gates) and gates[st["gate"]]["name"] in ("release", "gripper"):
                trim.update(d, period, still=float(np.linalg.norm(self.v_world)) < g.release_max_speed_m_s)
            if ph in ("descent", "release"):
                self._max_track = max(self._max_track, err)
                self.bus.publish(TrackingErrorEvent(error_m=round(err, 4), phase=ph))
                if err > self.cfg.tracking_error_max_m and st["gripper"] is None:
                    raise _TrackingAbort(err, ph)
            if st["frozen_at"] is None or st["gate"] >= len(gates):
                return
            gate = gates[st["gate"]]
            speed = float(np.linalg.norm(self.v_world))
            v_slow.add(t, self.v_world)  # the release gate's speed: the slow part of the velocity
            speed_slow = v_slow.speed_m_s()
            waited = t - st["frozen_at"]
            name = gate["name"]
            if name == "liftoff":
                if self.p_body_world[2] - st["z_ground"] >= self.cfg.liftoff_height_m:
                    pass_gate(t)
                elif waited > gate["wait"]:
                    raise _TrackingAbort(err, "takeoff", f"did not leave the ground within {gate['wait']:.0f} s of the "
                                                         "takeoff setpoint: check the vehicle (motors, thrust, PX4 takeoff "
                                                         "parameters); aborted")
                return
            if name == "takeoff_top":
                if abs(self.p_body_world[2] - p_sp[2]) <= max(g.approach_tolerance_m, 0.1) and speed <= 0.3:
                    pass_gate(t)
                elif waited > gate["wait"]:
                    raise _TrackingAbort(err, "takeoff", f"did not reach the takeoff altitude within {gate['wait']:.0f} s "
                                                         f"(off by {abs(self.p_body_world[2] - p_sp[2]):.2f} m): aborted")
                return
            if name == "approach":
                if err <= g.approach_tolerance_m and speed <= g.approach_max_speed_m_s:
                    pass_gate(t)
                elif waited > gate["wait"]:
                    raise _TrackingAbort(err, "settle", f"did not settle within {g.approach_tolerance_m * 100:.1f} cm "
                                                        f"of the approach pose in {gate['wait']:.0f} s "
                                                        f"(off by {err:.3f} m): aborted and climbed")
                return
            pg = frames.body_to_gripper(self.p_body_world, self.cfg.p_body_gripper)
            e_rel = float(np.linalg.norm(pg - m.release_p_world))
            if name == "release":
                if dwell.update(t, e_rel <= g.release_tolerance_m and speed_slow <= g.release_max_speed_m_s):
                    pass_gate(t)
                    self._gripper_info = {"sent_t_s": time.monotonic(), "error_at_send_m": round(e_rel, 4)}
                    self.bus.publish(GripperEvent(state="sent", detail=f"DO_GRIPPER release, instance {self.cfg.gripper_instance}"))
                    st["gripper"] = asyncio.create_task(self._gripper_release())
                elif waited > gate["wait"]:
                    raise _TrackingAbort(e_rel, "release", f"did not settle within {g.release_tolerance_m * 100:.1f} cm "
                                                           f"of the release point in {gate['wait']:.0f} s "
                                                           f"(off by {e_rel:.3f} m): aborted and climbed")
                return
            # gripper: hold at the release point until the vehicle's final answer
            task = st["gripper"]
            if task is None or not task.done():
                return
            try:
                out = task.result()
            except Exception as e:  # noqa: BLE001 - CommandFailed (DENIED / FAILED / TIMEOUT) or link error
                st["gripper_error"] = e
                self.bus.publish(GripperEvent(state="failed", detail=str(e)))
                pass_gate(t)
                return
            self._release_p = pg
            self._release_t = out.t_accepted_s
            self._gripper_info.update({"in_progress_after_s": None if out.t_in_progress_s is None else
                                       round(out.t_in_progress_s - out.t_sent_s, 3),
                                       "accepted_after_s": round(out.t_accepted_s - out.t_sent_s, 3),
                                       "accepted_t_s": out.t_accepted_s})
            self.bus.publish(GripperEvent(state="accepted", detail=f"after {out.t_accepted_s - out.t_sent_s:.2f} s"))
            self.bus.publish(ReleaseEvent(p_gripper_world=_tup(pg), error_m=round(e_rel, 4)))
            pass_gate(t)

        def finished(t: float) -> bool:
            return released() and mission_time(t) >= m.duration_s

        try:
            await self._stream(profile, finished, period, on_tick)
        except _AbortRequested as a:
            return await self._abort_flight(self.cfg.abort_action, VehicleStatus.ABORTED, f"aborted: {a.reason}")
        except _TrackingAbort as e:
            return await self._abort_flight("climb", VehicleStatus.TRACKING_ERROR, e.message)
        except _StreamStall as e:
            return await self._on_stall(e)
        finally:
            task = st["gripper"]
            if task is not None and not task.done():
                task.cancel()
        if st["gripper_error"] is not None:
            e = st["gripper_error"]
            return VehicleStatus.GRIPPER_FAILED, f"gripper release command failed ({e}); retracted and holding"
        return VehicleStatus.DONE, "placed: released at the planned point (the vehicle accepted the gripper command) and retracted"

    async def _gripper_release(self):
        """DO_GRIPPER through our own ack handling (vehicle/link.py): IN_PROGRESS, then ACCEPTED."""
        out = await self.link.command_long(MAV_CMD_DO_GRIPPER, (self.cfg.gripper_instance, GRIPPER_ACTION_RELEASE),
                                           timeout_s=self.cfg.gripper_timeout_s)
        if out.t_in_progress_s is not None:
            self.bus.publish(GripperEvent(state="in_progress", detail=f"after {out.t_in_progress_s - out.t_sent_s:.2f} s"))
        return out

    async def _on_stall(self, e: "_StreamStall") -> tuple[VehicleStatus, str]:
        """Our setpoints stopped arriving. Put the vehicle in Hold through a second path (a raw
        DO_SET_MODE), tear the stream down; PX4's own offboard-loss failsafe is the backstop."""
        self._phase("hold", "setpoint stall")
        self._teardown_stream()
        how = "PX4's offboard-loss failsafe (COM_OF_LOSS_T)"
        try:
            await self.link.command_long(176, (1.0, 4.0, 3.0), timeout_s=2.0)  # DO_SET_MODE: custom, AUTO, LOITER
            how = "a Hold command"
        except Exception:  # noqa: BLE001 - the link itself may be what failed
            pass
        return VehicleStatus.SETPOINT_STALL, (
            f"setpoint stall during {e.phase}: the vehicle saw no new setpoint for {e.age_s:.2f} s while the executor made "
            f"{e.sent} send calls; stopped and left holding via {how}. Nothing resumes on its own")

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
        else:  # stop where it is and hand over to PX4 Hold (which holds there too) at once
            t, p, v = np.array([0.0, 0.1]), np.stack([p_now, p_now]), np.zeros((2, 3))

        def profile(tt: float):
            i = min(int(np.searchsorted(t, tt)), len(t) - 1)
            return p[i], v[i]

        await self._stream(profile, lambda tt: tt > t[-1] + (0.3 if action == "climb" else 0.1), period)
        return status, msg


class _AbortRequested(Exception):
    def __init__(self, reason: str):
        self.reason = reason


class _StreamStall(Exception):
    def __init__(self, age_s: float, sent: int, phase: str = ""):
        self.age_s, self.sent, self.phase = age_s, sent, phase


class _TrackingAbort(Exception):
    def __init__(self, err_m: float, phase: str, why: str = ""):
        self.message = why or (f"tracking error {err_m:.3f} m during {phase} exceeded the bound: "
                               "aborted and climbed to the safe altitude")


def _raise_thread_priority() -> None:
    """nice -10 for this thread (and the MAVSDK threads it creates after), when allowed.
    Why: the SCHED_FIFO setpoint thread still needs the GIL, and a normal-priority thread of this
    process holding it while preempted by other processes is a priority inversion: on this 2-core
    host at load 6-10 it showed as 200+ ms gaps in the stream and in the vision feed."""
    import os
    try:
        os.setpriority(os.PRIO_PROCESS, 0, min(os.getpriority(os.PRIO_PROCESS, 0), -10))
    except (AttributeError, PermissionError, OSError):
        pass


def _tup(a) -> tuple[float, float, float]:
    return tuple(round(float(x), 4) for x in a)
