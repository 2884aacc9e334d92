"""The simulated vehicle's configuration: start state, disturbances, failures to exercise, and what
it imitates of stock PX4 (gripper timing, takeoff ramp, estimate noise)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from .dynamics import MultirotorParams


@dataclass
class SimConfig:
    port: int = 14540                 # ground station port to send to
    host: str = "127.0.0.1"
    start: str = "landed"             # "landed" | "hover"
    hover_alt_m: float = 2.35         # body altitude above home when starting in hover
    p_body_gripper: tuple = (0.0, 0.0, -0.35)
    home_world: tuple = (0.0, 0.0, 0.0)  # home (local NED origin) in world, axes aligned
    wind_world: tuple = (0.0, 0.0, 0.0)  # steady wind, m/s
    gust_world: tuple = (0.0, 0.0, 0.0)  # extra wind while the gripper is below gust_below_z_world
    gust_below_z_world: float = -math.inf
    deny_arming: bool = False
    refuse_offboard: bool = False
    ignore_commands: tuple = ()       # MAV_CMD ids never answered (to exercise command timeouts)
    physics_rate_hz: float = 250.0
    position_rate_hz: float = 50.0
    events_path: str | None = None
    params: MultirotorParams = field(default_factory=MultirotorParams)
    gripper_delay_s: float = 1.07      # PX4 payload_deliverer: IN_PROGRESS, then ACCEPTED this much later
    gripper_result: str = "accepted"   # "accepted" | "denied" (the final ack)
    takeoff_ramp_s: float = 3.0        # PX4 MPC_TKO_RAMP_T: leaves the ground ~0.93 of it after the takeoff setpoint
    estimate_noise_m: float = 0.0      # 1-sigma of the reported position's error (random walk, tau 2 s)
    reported_sigma_m: float = 0.002    # covariance reported when estimate_noise_m is 0 (motion-capture grade)
