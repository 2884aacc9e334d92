"""The mission's gates and the clock they stop. Pure: no I/O, no clocks of their own (times are passed in).

The mission clock stops at a gate's mission time until the gate's condition holds, then runs on
shifted by the wait. Takeoff: PX4 ramps thrust (MPC_TKO_RAMP_T) before the vehicle leaves the
ground, so the profile waits at a low point until it is airborne (liftoff), and at the top until it
has the altitude (takeoff_top). At the approach pose: settled before the descent starts, so the
descent's tracking error measures drift, not transit lag. At the release point: settled and held
(release), then the gripper command and its final ACCEPTED ack (gripper; PX4 acks IN_PROGRESS at
once, ACCEPTED ~1 s later). A gate that does not pass within its wait aborts the flight (climb).

quality.Gates holds the thresholds (widened to the estimate's covariance); these objects apply them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .flight import TrackingAbort
from .hold import Dwell
from .mission import Mission
from .quality import Gates


class GateTimeout(TrackingAbort):
    """A gate whose condition did not hold within its wait: abort and climb."""


@dataclass(frozen=True)
class GateReading:
    """What a gate judges at one tick, all world frame."""
    waited_s: float                # since the mission clock stopped at this gate
    p_body_world: np.ndarray       # measured
    p_plan_body_world: np.ndarray  # the plan here (without the hold trim)
    error_m: float                 # tracking error as judged this tick
    speed_m_s: float
    speed_slow_m_s: float          # mean velocity over the release window (hold.WindowedVelocity)
    release_error_m: float         # measured gripper point to the planned release point


class Gate:
    name = "gate"
    phase = ""          # the flight phase reported while the clock waits here

    def __init__(self, t_s: float, wait_s: float):
        self.t_s, self.wait_s = float(t_s), float(wait_s)

    def check(self, t_s: float, r: GateReading) -> bool:
        """True when the gate passes now; raises GateTimeout once the wait ran out without it."""
        raise NotImplementedError

    def _expired(self, r: GateReading, error_m: float, why: str) -> bool:
        if r.waited_s > self.wait_s:
            raise GateTimeout(error_m, self.phase, why)
        return False


class LiftoffGate(Gate):
    name, phase = "liftoff", "takeoff"

    def __init__(self, t_s: float, wait_s: float, z_ground_world: float, liftoff_height_m: float):
        super().__init__(t_s, wait_s)
        self.z_ground_world, self.liftoff_height_m = float(z_ground_world), float(liftoff_height_m)

    def check(self, t_s: float, r: GateReading) -> bool:
        if r.p_body_world[2] - self.z_ground_world >= self.liftoff_height_m:
            return True
        return self._expired(r, r.error_m, f"did not leave the ground within {self.wait_s:.0f} s of the takeoff "
                                           "setpoint: check the vehicle (motors, thrust, PX4 takeoff parameters); aborted")


class TakeoffTopGate(Gate):
    name, phase = "takeoff_top", "takeoff"

    def __init__(self, t_s: float, wait_s: float, tolerance_m: float, max_speed_m_s: float = 0.3):
        super().__init__(t_s, wait_s)
        self.tolerance_m, self.max_speed_m_s = float(tolerance_m), float(max_speed_m_s)

    def check(self, t_s: float, r: GateReading) -> bool:
        dz = abs(r.p_body_world[2] - r.p_plan_body_world[2])
        if dz <= self.tolerance_m and r.speed_m_s <= self.max_speed_m_s:
            return True
        return self._expired(r, r.error_m, f"did not reach the takeoff altitude within {self.wait_s:.0f} s "
                                           f"(off by {dz:.2f} m): aborted")


class ApproachGate(Gate):
    """Settled at the approach pose before the descent."""
    name, phase = "approach", "settle"

    def __init__(self, t_s: float, wait_s: float, tolerance_m: float, max_speed_m_s: float):
        super().__init__(t_s, wait_s)
        self.tolerance_m, self.max_speed_m_s = float(tolerance_m), float(max_speed_m_s)

    def check(self, t_s: float, r: GateReading) -> bool:
        if r.error_m <= self.tolerance_m and r.speed_m_s <= self.max_speed_m_s:
            return True
        return self._expired(r, r.error_m, f"did not settle within {self.tolerance_m * 100:.1f} cm of the approach "
                                           f"pose in {self.wait_s:.0f} s (off by {r.error_m:.3f} m): aborted and climbed")


class ReleaseGate(Gate):
    """The gripper point within tolerance of the release point and slow, held unbroken for dwell_s:
    settled, not swinging through it (the gripper then takes ~1 s to open wherever a swing goes)."""
    name, phase = "release", "release"

    def __init__(self, t_s: float, wait_s: float, tolerance_m: float, max_speed_m_s: float, dwell_s: float):
        super().__init__(t_s, wait_s)
        self.tolerance_m, self.max_speed_m_s = float(tolerance_m), float(max_speed_m_s)
        self.dwell = Dwell(dwell_s)

    def check(self, t_s: float, r: GateReading) -> bool:
        if self.dwell.update(t_s, r.release_error_m <= self.tolerance_m and r.speed_slow_m_s <= self.max_speed_m_s):
            return True
        return self._expired(r, r.release_error_m, f"did not settle within {self.tolerance_m * 100:.1f} cm of the "
                                                   f"release point in {self.wait_s:.0f} s "
                                                   f"(off by {r.release_error_m:.3f} m): aborted and climbed")


class GripperGate(Gate):
    """Holds at the release point until the vehicle's final answer to the gripper command (no wait
    limit here: the command has its own timeout). `done` is set by whoever awaits the command."""
    name, phase = "gripper", "release"

    def __init__(self, t_s: float):
        super().__init__(t_s, math.inf)
        self.done = False

    def check(self, t_s: float, r: GateReading) -> bool:
        return self.done


def mission_gates(m: Mission, g: Gates, *, liftoff_wait_s: float, liftoff_height_m: float, settle_wait_s: float,
                  release_wait_s: float, release_dwell_s: float) -> list[Gate]:
    """The gates of a mission, in mission-time order: takeoff (if it has one), approach (if it
    descends), release, gripper."""
    gates: list[Gate] = []
    i_to = [i for i, ph in enumerate(m.phase) if ph == "takeoff"]
    if i_to:
        z0 = m.p_body_world[i_to[0], 2]
        # half a metre up the takeoff profile: PX4's ramp has lifted off by then (or it never will)
        i_lift = next((i for i in i_to if m.p_body_world[i, 2] - z0 >= 0.5), i_to[-1])
        gates.append(LiftoffGate(m.t_s[i_lift], liftoff_wait_s, m.p_body_world[0, 2], liftoff_height_m))
        gates.append(TakeoffTopGate(m.t_s[i_to[-1]], settle_wait_s, max(g.approach_tolerance_m, 0.1)))
    if m.kind == "move":   # no descent, no release: settled at the target, then the flight holds there
        gates.append(ApproachGate(m.t_s[-1], settle_wait_s, g.approach_tolerance_m, g.approach_max_speed_m_s))
        return gates
    if m.t_descent_s is not None and m.t_descent_s < m.t_release_s:
        gates.append(ApproachGate(m.t_descent_s, settle_wait_s, g.approach_tolerance_m, g.approach_max_speed_m_s))
    gates.append(ReleaseGate(m.t_release_s, release_wait_s, g.release_tolerance_m, g.release_max_speed_m_s,
                             release_dwell_s))
    gates.append(GripperGate(m.t_release_s))
    return gates


class GateClock:
    """Stream time -> mission time, stopped at the current gate until it passes."""

    def __init__(self, gates: list[Gate]):
        self.gates = list(gates)
        self._i = 0
        self.shift_s = 0.0                   # total time spent waiting at passed gates
        self.frozen_at_s: float | None = None  # stream time the clock stopped at the current gate

    @property
    def current(self) -> Gate | None:
        return self.gates[self._i] if self._i < len(self.gates) else None

    @property
    def done(self) -> bool:
        """Every gate passed (the gripper's included)."""
        return self._i >= len(self.gates)

    def mission_time(self, t_s: float) -> float:
        tm = t_s - self.shift_s
        gate = self.current
        return tm if gate is None else min(tm, gate.t_s)

    def stopped(self, t_s: float) -> bool:
        """Whether the clock stands at the current gate at stream time t_s (records when it stopped)."""
        gate = self.current
        if gate is None or t_s - self.shift_s < gate.t_s:
            return False
        if self.frozen_at_s is None:
            self.frozen_at_s = t_s
        return True

    def waited_s(self, t_s: float) -> float:
        return 0.0 if self.frozen_at_s is None else t_s - self.frozen_at_s

    def pass_gate(self, t_s: float) -> None:
        self.shift_s = t_s - self.current.t_s
        self._i += 1
        self.frozen_at_s = None
        # a gate at the same mission time (release -> gripper) stops the clock at once
        gate = self.current
        if gate is not None and gate.t_s <= t_s - self.shift_s:
            self.frozen_at_s = t_s
