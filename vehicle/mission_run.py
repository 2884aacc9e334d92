"""One pass through a mission: what to stream at each tick (the mission profile on the gate clock,
plus the hold trim) and what to judge (tracking error, the gates, the gripper's answer).

The executor's stream loop calls `profile(t)` then `on_tick(t, p)` every tick and stops when
`finished(t)`; a judgement that ends the flight raises (TrackingAbort, GateTimeout).
"""
from __future__ import annotations

import asyncio
import time
from typing import Awaitable, Callable

import numpy as np

from . import frames
from .events import EventBus, GripperEvent, ReleaseEvent, TrackingErrorEvent
from .flight import Flight, TrackingAbort
from .gates import GateClock, GateReading, GripperGate, ReleaseGate, mission_gates
from .hold import HoldTrim, WindowedVelocity, descent_tracking_error_m
from .mission import Mission
from .quality import Gates
from .telemetry import Telemetry, tup

DESCENT_PHASES = ("descent", "release")


class MissionRun:
    def __init__(self, m: Mission, cfg, gates: Gates, telemetry: Telemetry, bus: EventBus, flight: Flight,
                 set_phase: Callable[[str], None], release_gripper: Callable[[], Awaitable]):
        self.m, self.cfg, self.g, self.tel, self.bus, self.flight = m, cfg, gates, telemetry, bus, flight
        self._set_phase, self._release_gripper = set_phase, release_gripper
        self.period_s = 1.0 / cfg.setpoint_rate_hz
        self.clock = GateClock(mission_gates(m, gates, liftoff_wait_s=cfg.liftoff_wait_s,
                                             liftoff_height_m=cfg.liftoff_height_m, settle_wait_s=cfg.settle_wait_s,
                                             release_wait_s=cfg.release_wait_s, release_dwell_s=cfg.release_dwell_s))
        self.trim = HoldTrim(cfg.hold_trim_gain_per_s, cfg.hold_trim_max_m)
        self.v_slow = WindowedVelocity(cfg.release_speed_window_s)
        self.phase = m.phase[0]
        self.p_plan: np.ndarray | None = None     # the plan's body point at this tick (without the trim)
        self.gripper_task: asyncio.Task | None = None
        self.gripper_error: Exception | None = None

    # ------------------------------------------------------------------ what to stream
    def profile(self, t: float):
        """(position, velocity, acceleration or None[, world yaw deg when the plan has one]) to stream
        at stream time t."""
        tm = self.clock.mission_time(t)
        p, v, ph = self.m.sample(tm)
        self.p_plan = p
        ff = self.cfg.acceleration_feedforward
        yaw = () if self.m.yaw_world_deg is None else (self.m.yaw_at(tm),)
        if self.clock.stopped(t):
            self.phase = self.clock.current.phase
            return p + self.trim.trim_world, np.zeros(3), np.zeros(3) if ff else None, *yaw
        self.phase = ph
        return p + self.trim.trim_world, v, self.m.acceleration(tm) if ff else None, *yaw

    def finished(self, t: float) -> bool:
        return self.clock.done and self.clock.mission_time(t) >= self.m.duration_s

    # ------------------------------------------------------------------ what to judge
    def on_tick(self, t: float, p_cmd: np.ndarray) -> None:
        ph = self.phase
        self._set_phase(ph)
        tel = self.tel
        if tel.p_body_world is None or time.monotonic() - tel.t_position_s > self.cfg.tracking_max_age_s:
            return  # never judge on stale telemetry (a link loss is the link check's business)
        p_sp = self.p_plan if self.p_plan is not None else p_cmd  # judged against the plan, not the trim
        d = tel.p_body_world - p_sp
        err = descent_tracking_error_m(d) if ph in DESCENT_PHASES else float(np.linalg.norm(d))
        gate = self.clock.current
        at_gate = self.clock.frozen_at_s is not None and gate is not None
        if at_gate and isinstance(gate, (ReleaseGate, GripperGate)):
            self.trim.update(d, self.period_s, still=float(np.linalg.norm(tel.v_world)) < self.g.release_max_speed_m_s)
        if ph in DESCENT_PHASES:
            self.flight.max_tracking_error_m = max(self.flight.max_tracking_error_m, err)
            self.bus.publish(TrackingErrorEvent(error_m=round(err, 4), phase=ph))
            if err > self.cfg.tracking_error_max_m and self.gripper_task is None:
                raise TrackingAbort(err, ph)
        if ph == "move" and err > self.cfg.move_tracking_error_max_m:
            raise TrackingAbort(err, ph, f"tracking error {err:.3f} m during the move exceeded the "
                                         f"{self.cfg.move_tracking_error_max_m:.2f} m bound: stopped and holding")
        if not at_gate:
            return
        self.v_slow.add(t, tel.v_world)  # the release gate's speed: the slow part of the velocity
        p_gripper = frames.body_to_gripper(tel.p_body_world, self.cfg.p_body_gripper)
        e_rel = float(np.linalg.norm(p_gripper - self.m.release_p_world))
        r = GateReading(waited_s=self.clock.waited_s(t), p_body_world=tel.p_body_world, p_plan_body_world=p_sp,
                        error_m=err, speed_m_s=float(np.linalg.norm(tel.v_world)), speed_slow_m_s=self.v_slow.speed_m_s(),
                        release_error_m=e_rel)
        if isinstance(gate, GripperGate):
            gate.done = self.gripper_task is not None and self.gripper_task.done()
        if not gate.check(t, r):
            return
        if isinstance(gate, GripperGate):
            self._on_gripper_answer(p_gripper, e_rel)
        self.clock.pass_gate(t)
        if isinstance(gate, ReleaseGate):
            self._send_gripper(e_rel)

    def _send_gripper(self, e_rel: float) -> None:
        self.flight.gripper_info = {"sent_t_s": time.monotonic(), "error_at_send_m": round(e_rel, 4)}
        self.bus.publish(GripperEvent(state="sent", detail=f"DO_GRIPPER release, instance {self.cfg.gripper_instance}"))
        self.gripper_task = asyncio.create_task(self._release_gripper())

    def _on_gripper_answer(self, p_gripper: np.ndarray, e_rel: float) -> None:
        """The vehicle's final answer to the release command (the gripper gate passes either way)."""
        try:
            out = self.gripper_task.result()
        except Exception as e:  # noqa: BLE001 - CommandFailed (DENIED / FAILED / TIMEOUT) or link error
            self.gripper_error = e
            self.bus.publish(GripperEvent(state="failed", detail=str(e)))
            return
        fl = self.flight
        fl.release_p_world, fl.release_t_s = p_gripper, out.t_accepted_s
        yaw_ned = getattr(self.tel, "yaw_ned_deg", None)   # the heading then (a telemetry without attitude: none)
        if yaw_ned is not None:
            fl.release_yaw_world_deg = frames.yaw_ned_to_world_deg(yaw_ned, self.cfg.T_world_home)
        fl.gripper_info.update({"in_progress_after_s": None if out.t_in_progress_s is None else
                                round(out.t_in_progress_s - out.t_sent_s, 3),
                                "accepted_after_s": round(out.t_accepted_s - out.t_sent_s, 3),
                                "accepted_t_s": out.t_accepted_s})
        self.bus.publish(GripperEvent(state="accepted", detail=f"after {out.t_accepted_s - out.t_sent_s:.2f} s"))
        self.bus.publish(ReleaseEvent(p_gripper_world=tup(p_gripper), error_m=round(e_rel, 4)))

    def cancel_gripper(self) -> None:
        if self.gripper_task is not None and not self.gripper_task.done():
            self.gripper_task.cancel()
