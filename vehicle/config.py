"""The executor's configuration: everything one flight depends on, validated on construction.

Units in names; world frame (z-up, metres) unless a name says otherwise. Built in one place only,
`vehicle.profile.executor_config(profile, overrides)`: the CLI and the console reach it through a
vehicle profile and overrides of single fields (tests/vehicle/test_profile.py checks nothing else
builds one); `Executor(config)` does no I/O.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import frames
from .safety import Geofence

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
    move_tracking_error_max_m: float = 0.5  # during a move to a viewpoint (vehicle/move.py)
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
