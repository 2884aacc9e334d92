"""What a flight reports: ExecutionResult (the JSON the CLI prints and the console stores) and the
interval statistics of a setpoint stream."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .status import VehicleStatus


@dataclass
class ExecutionResult:
    status: VehicleStatus
    message: str = ""
    release_p_world: list[float] | None = None   # measured gripper point when the gripper opened
    release_error_m: float | None = None          # vs the plan's release point
    release_yaw_deg: float | None = None          # measured heading (world ENU yaw) when the gripper opened
    release_yaw_error_deg: float | None = None    # vs the plan's release yaw (a plan with yaw only)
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
                "vehicle_worst_gaps": self.vehicle_worst_gaps, "reboot_required": self.reboot_required} | (
            {} if self.release_yaw_deg is None else {"release_yaw_deg": self.release_yaw_deg,
                                                     "release_yaw_error_deg": self.release_yaw_error_deg})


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


def flight_result(status: VehicleStatus, message: str, flight, plan, duration_s: float, *, quality=None,
                  pose_source=None, reboot_required=()) -> ExecutionResult:
    """The result of one flight (vehicle.flight.Flight): the rate figures from the vehicle's echo of
    the setpoints where it echoed them (its own clock), else from our send calls."""
    sends = flight.sends
    rate, p99, gap = interval_stats(sends)
    res = ExecutionResult(status=status, message=message, setpoint_rate_hz=rate, setpoint_interval_p99_ms=p99,
                          max_gap_ms=gap, setpoints_sent=len(sends), duration_s=duration_s,
                          max_tracking_error_m=flight.max_tracking_error_m, phases=list(flight.phases),
                          sent_rate_hz=rate, sent_interval_p99_ms=p99, sent_max_gap_ms=gap,
                          setpoints_seen_at_vehicle=len(flight.echo.t_ms), release_t_s=flight.release_t_s,
                          gripper=flight.gripper_info, gates=flight.gates.to_dict() if flight.gates else None,
                          pose_source=pose_source.stats() if pose_source is not None else None,
                          reboot_required=list(reboot_required))
    if quality is not None:
        res.position_quality = {"sigma_xy_m": round(quality.sigma_xy_m, 4), "sigma_z_m": round(quality.sigma_z_m, 4),
                                "source": quality.source}
    figures = flight.echo.figures()
    if figures is not None:
        res.setpoint_rate_hz, res.setpoint_interval_p99_ms, res.max_gap_ms, res.vehicle_worst_gaps = figures
        res.setpoint_measured_at = "vehicle"
    if flight.release_p_world is not None and plan is not None:
        res.release_p_world = [round(float(x), 4) for x in flight.release_p_world]
        res.release_error_m = round(float(np.linalg.norm(flight.release_p_world - plan.release_p_world)), 4)
    y_plan = getattr(plan, "release_yaw_deg", None)
    if flight.release_yaw_world_deg is not None and y_plan is not None:
        res.release_yaw_deg = round(float(flight.release_yaw_world_deg), 3)
        res.release_yaw_error_deg = round(abs((flight.release_yaw_world_deg - y_plan + 180.0) % 360.0 - 180.0), 3)
    return res
