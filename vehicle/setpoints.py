"""The offboard setpoints on their way to PX4 and back: the send path the streamer thread calls
(world body setpoint -> PX4 local NED -> MAVSDK), and the vehicle's echo that verifies them.

Verification: PX4 streams the setpoint it tracks (POSITION_TARGET_LOCAL_NED). Every setpoint of
ours carries a sequence code in its yaw (streamer.YAW_CODES), so a new code in the echo is one of
ours received, and a code that stops changing while the echoes go on is a stream that stopped at
the vehicle - whatever our send calls say (the failure seen on PX4 in issue 12).
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np

from . import frames
from .mavsdk_sync import sync_plugin
from .px4 import MAV_FRAME_LOCAL_NED
from .result import interval_stats, segmented_interval_stats
from .streamer import YAW_CODE_OFFSET_STEPS, YAW_CODE_STEP_DEG, YAW_CODES

# send(p_body_world, v_world, seq, a_world or None): what the streamer thread calls per setpoint
SendFn = Callable[[np.ndarray, np.ndarray, int, "np.ndarray | None"], None]
# wraps the send path (tests: a send that stalls - every call returns, nothing goes out)
SendWrapper = Callable[[SendFn], SendFn]


class OffboardSetpoints:
    """MAVSDK's offboard plugin for one flight: start/stop of the mode (async) and the synchronous
    setpoint send the streamer thread calls. Frames from cfg at each send (home can move on connect)."""

    def __init__(self, system, cfg):
        from mavsdk.asyncio.plugins.offboard import OffboardAsync
        self.cfg = cfg
        self.plugin = OffboardAsync(system)
        self._sync = sync_plugin(self.plugin)  # same instance that start() checks for a setpoint

    def send(self, p_body_world: np.ndarray, v_world: np.ndarray, seq: int = 0,
             a_world: np.ndarray | None = None, yaw_world_deg: float | None = None) -> None:
        """Runs on the streamer thread. The yaw (the plan's, in NED, or 0) carries the sequence code
        the echo is checked against."""
        from mavsdk.asyncio.plugins.offboard import AccelerationNed, PositionNedYaw, VelocityNedYaw
        sync = self._sync
        if sync is None:
            return  # destroyed: the stream is being torn down
        T = self.cfg.T_world_home
        n, e, d = (float(x) for x in frames.world_to_ned(p_body_world, T))
        vn, ve, vd = (float(x) for x in frames.vel_world_to_ned(v_world, T))
        yaw_ned = 0.0 if yaw_world_deg is None else frames.yaw_world_to_ned_deg(yaw_world_deg, T)
        yaw_deg = encode_yaw_deg(yaw_ned, seq)
        if a_world is None:
            sync.set_position_velocity_ned(PositionNedYaw(n, e, d, yaw_deg), VelocityNedYaw(vn, ve, vd, 0.0))
            return
        an, ae, ad = (float(x) for x in frames.vel_world_to_ned(a_world, T))
        sync.set_position_velocity_acceleration_ned(PositionNedYaw(n, e, d, yaw_deg), VelocityNedYaw(vn, ve, vd, 0.0),
                                                    AccelerationNed(an, ae, ad))

    def destroy(self) -> None:
        """Stops MAVSDK's own resending of the last setpoint too."""
        self._sync = None
        self.plugin.destroy()


_QUANTUM_DEG = YAW_CODES * YAW_CODE_STEP_DEG


def encode_yaw_deg(yaw_ned_deg: float, seq: int) -> float:
    """The yaw (deg, NED) a setpoint is sent with: yaw_ned_deg to within 0.08 deg, carrying seq's code.
    Yaw 0 (no planned yaw) is sent as before: the code alone (0 ... 0.07 deg)."""
    base = round(((float(yaw_ned_deg) + 180.0) % 360.0 - 180.0) / _QUANTUM_DEG) * _QUANTUM_DEG
    code = seq % YAW_CODES
    if base == 0.0:
        return code * YAW_CODE_STEP_DEG
    if base >= 180.0:
        base -= 360.0
    return base + (code + YAW_CODE_OFFSET_STEPS) * YAW_CODE_STEP_DEG


def yaw_code(yaw_rad: float | None) -> int | None:
    """The sequence code a setpoint's yaw carries, or None when the yaw is not one of ours."""
    if yaw_rad is None or not math.isfinite(yaw_rad):
        return None
    steps = math.degrees(yaw_rad) / YAW_CODE_STEP_DEG
    code = int(round(steps))
    if 0 <= code < YAW_CODES and abs(steps - code) <= 0.25:
        return code   # no planned yaw: the code alone
    k = int(round(steps - YAW_CODE_OFFSET_STEPS))
    if abs(steps - YAW_CODE_OFFSET_STEPS - k) <= 0.02:   # float32 radians: ~0.0015 steps near 180 deg
        return k % YAW_CODES
    return None


class SetpointEcho:
    """The vehicle's echo of one flight's setpoints, on the vehicle's clock (time_boot_ms)."""

    def __init__(self, stall_detect_s: float):
        self.stall_detect_s = float(stall_detect_s)
        self.t_ms: list[float] = []      # vehicle time when each new code of ours first showed
        self.phase: list[str] = []       # the flight phase then
        self.breaks: list[int] = []      # indices where PX4 had tracked a setpoint of its own in between
        self.last_ms = 0.0               # vehicle time of the latest echo, ours or not
        self.stalled = False
        self._code: int | None = None
        self._ours = False               # the latest echo was one of ours

    def on_message(self, f: dict, phase: str) -> None:
        """One POSITION_TARGET_LOCAL_NED (fields as vehicle.link delivers them), seen in offboard."""
        self.last_ms = float(f.get("time_boot_ms", 0.0))
        ours_before, self._ours = self._ours, False
        code = yaw_code(f.get("yaw")) if f.get("coordinate_frame") == MAV_FRAME_LOCAL_NED else None
        if code is None:
            return  # not one of ours: PX4 tracks a setpoint of its own (its takeoff ramp, a failsafe)
        if code != self._code:
            if not ours_before and self.t_ms:
                self.breaks.append(len(self.t_ms))
            self._code = code
            self.t_ms.append(self.last_ms)
            self.phase.append(phase)
        self._ours = True

    def new_stall_s(self) -> float | None:
        """How long no new setpoint of ours has shown, the first time that exceeds stall_detect_s
        (then None again: one stall per flight). Judged on the vehicle's clock: a late event loop
        delays the echoes and this check alike, so a loaded host cannot fake a stall; while PX4
        tracks a setpoint of its own (the takeoff ramp) ours cannot be judged."""
        if self.stalled or not self.t_ms:
            return None
        age_s = (self.last_ms - self.t_ms[-1]) / 1000.0
        if age_s <= self.stall_detect_s or not self._ours:
            return None
        self.stalled = True
        return age_s

    def recent(self, window_s: float = 1.0) -> tuple[float, float]:
        """(rate_hz, max gap ms) over the last window_s of vehicle time."""
        t_v = self.t_ms[-1]
        rate, _, gap = interval_stats([t / 1000.0 for t in self.t_ms if t >= t_v - window_s * 1000.0])
        return rate, gap

    def figures(self) -> tuple[float, float, float, list[dict]] | None:
        """(rate_hz, p99 interval ms, max gap ms, the three worst gaps with their phase), or None
        with fewer than two setpoints seen. Intervals that end in the takeoff phase measure PX4's
        takeoff handling (it holds its own setpoint while it ramps), not the stream: left out of
        the figures, kept in the worst gaps."""
        if len(self.t_ms) < 2:
            return None
        brk = sorted(set(self.breaks) | {i for i, ph in enumerate(self.phase) if ph == "takeoff"})
        rate, p99, gap = segmented_interval_stats([t / 1000.0 for t in self.t_ms], brk)
        d = np.diff(np.asarray(self.t_ms, float))
        for b in self.breaks:
            if 0 < b <= len(d):
                d[b - 1] = 0.0
        worst = np.argsort(d)[::-1][:3]
        return rate, p99, gap, [{"gap_ms": round(float(d[i]), 1), "phase": self.phase[i + 1]} for i in worst]
