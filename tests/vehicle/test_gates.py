"""vehicle/gates.py: each gate on its own, the mission clock they stop, and the gates a mission gets."""
from __future__ import annotations

import math

import numpy as np
import pytest

from vehicle.demo_plan import simple_placement_plan
from vehicle.gates import (ApproachGate, GateClock, GateReading, GateTimeout, GripperGate, LiftoffGate, ReleaseGate,
                           TakeoffTopGate, mission_gates)
from vehicle.mission import build_mission
from vehicle.quality import PositionQuality, derive_gates

GATES = derive_gates(None, approach_tolerance_m=0.05, approach_max_speed_m_s=0.1, release_tolerance_m=0.01,
                     release_max_speed_m_s=0.05, placement_tolerance_m=0.03, k_sigma=2.0)
WAITS = dict(liftoff_wait_s=10.0, liftoff_height_m=0.15, settle_wait_s=6.0, release_wait_s=4.0, release_dwell_s=0.3)


def reading(waited_s=0.0, p=(0.0, 0.0, 1.0), p_plan=(0.0, 0.0, 1.0), error_m=0.0, speed=0.0, speed_slow=0.0,
            release_error_m=0.0) -> GateReading:
    return GateReading(waited_s=waited_s, p_body_world=np.asarray(p, float), p_plan_body_world=np.asarray(p_plan, float),
                       error_m=error_m, speed_m_s=speed, speed_slow_m_s=speed_slow, release_error_m=release_error_m)


def test_liftoff_passes_once_clear_of_the_ground_and_times_out_with_a_reason():
    g = LiftoffGate(t_s=1.0, wait_s=10.0, z_ground_world=0.0, liftoff_height_m=0.15)
    assert not g.check(0.0, reading(waited_s=9.9, p=(0, 0, 0.1)))   # still ramping on the ground
    assert g.check(0.0, reading(waited_s=3.0, p=(0, 0, 0.16)))
    with pytest.raises(GateTimeout, match="did not leave the ground within 10 s"):
        g.check(0.0, reading(waited_s=10.1, p=(0, 0, 0.05)))


def test_takeoff_top_needs_the_altitude_and_a_slow_vehicle():
    g = TakeoffTopGate(t_s=5.0, wait_s=6.0, tolerance_m=0.1)
    assert g.check(0.0, reading(p=(0.3, 0, 1.95), p_plan=(0, 0, 2.0), speed=0.2))  # z only: xy is not judged here
    assert not g.check(0.0, reading(p=(0, 0, 1.85), p_plan=(0, 0, 2.0), speed=0.0))
    assert not g.check(0.0, reading(p=(0, 0, 2.0), p_plan=(0, 0, 2.0), speed=0.4))
    with pytest.raises(GateTimeout, match=r"off by 0.15 m"):
        g.check(0.0, reading(waited_s=6.5, p=(0, 0, 1.85), p_plan=(0, 0, 2.0)))


def test_approach_settles_on_tracking_error_and_speed():
    g = ApproachGate(t_s=8.0, wait_s=6.0, tolerance_m=0.05, max_speed_m_s=0.1)
    assert g.check(0.0, reading(error_m=0.04, speed=0.05))
    assert not g.check(0.0, reading(error_m=0.06, speed=0.05))
    assert not g.check(0.0, reading(error_m=0.01, speed=0.2))
    with pytest.raises(GateTimeout) as e:
        g.check(0.0, reading(waited_s=6.1, error_m=0.08))
    assert "5.0 cm of the approach pose" in e.value.message and "climbed" in e.value.message


def test_release_needs_the_condition_held_unbroken_for_the_dwell():
    g = ReleaseGate(t_s=12.0, wait_s=4.0, tolerance_m=0.01, max_speed_m_s=0.05, dwell_s=0.3)
    inside = dict(release_error_m=0.008, speed_slow=0.02)
    assert not g.check(0.0, reading(**inside))
    assert not g.check(0.2, reading(**inside))
    assert not g.check(0.25, reading(release_error_m=0.012, speed_slow=0.02))  # swung out: the dwell restarts
    assert not g.check(0.3, reading(**inside))
    assert not g.check(0.5, reading(**inside))
    assert g.check(0.6, reading(**inside))
    slow_but_drifting = ReleaseGate(12.0, 4.0, 0.01, 0.05, 0.0)
    assert not slow_but_drifting.check(0.0, reading(release_error_m=0.005, speed_slow=0.06))


def test_release_timeout_reports_the_distance_to_the_release_point():
    g = ReleaseGate(t_s=12.0, wait_s=4.0, tolerance_m=0.01, max_speed_m_s=0.05, dwell_s=0.3)
    with pytest.raises(GateTimeout) as e:
        g.check(0.0, reading(waited_s=4.1, release_error_m=0.023, error_m=0.5))
    assert "1.0 cm of the release point in 4 s" in e.value.message and "0.023 m" in e.value.message


def test_gripper_gate_waits_for_the_answer_without_a_limit_of_its_own():
    g = GripperGate(t_s=12.0)
    assert g.wait_s == math.inf
    assert not g.check(0.0, reading(waited_s=1e6))
    g.done = True
    assert g.check(0.0, reading())


def test_the_clock_stops_at_a_gate_and_runs_on_shifted_by_the_wait():
    a, b = ApproachGate(2.0, 6.0, 0.05, 0.1), ReleaseGate(5.0, 4.0, 0.01, 0.05, 0.3)
    clock = GateClock([a, b, GripperGate(5.0)])
    assert clock.mission_time(1.5) == 1.5 and not clock.stopped(1.5)
    assert clock.stopped(2.0) and clock.frozen_at_s == 2.0
    assert clock.mission_time(3.7) == 2.0 and clock.waited_s(3.7) == pytest.approx(1.7)  # waits at the gate
    clock.pass_gate(3.7)
    assert clock.current is b and clock.frozen_at_s is None
    assert clock.mission_time(4.7) == pytest.approx(3.0)  # 1.7 s late from here on
    assert clock.stopped(6.7) and clock.mission_time(9.0) == 5.0


def test_back_to_back_gates_stop_the_clock_at_once():
    clock = GateClock([ReleaseGate(5.0, 4.0, 0.01, 0.05, 0.3), GripperGate(5.0)])
    assert clock.stopped(5.0)
    clock.pass_gate(5.4)
    assert isinstance(clock.current, GripperGate) and clock.frozen_at_s == 5.4  # no tick of motion between
    clock.pass_gate(6.5)
    assert clock.done and clock.current is None and clock.mission_time(7.0) == pytest.approx(5.5)


def test_a_landed_start_gets_takeoff_gates_a_hover_start_does_not():
    plan = simple_placement_plan((0.4, 0.2, 0.4))
    landed = build_mission(plan, (0.0, 0.0, 0.0), landed=True)
    names = [g.name for g in mission_gates(landed, GATES, **WAITS)]
    assert names == ["liftoff", "takeoff_top", "approach", "release", "gripper"]
    hover = build_mission(plan, plan.p_world[0] + (0.0, 0.0, 0.35), landed=False)
    gates = mission_gates(hover, GATES, **WAITS)
    assert [g.name for g in gates] == ["approach", "release", "gripper"]
    assert [g.t_s for g in gates] == sorted(g.t_s for g in gates)
    assert gates[0].t_s == pytest.approx(hover.t_descent_s) and gates[1].t_s == pytest.approx(hover.t_release_s)


def test_gates_take_their_thresholds_from_the_estimate():
    wide = derive_gates(PositionQuality(0.007, 0.007, "ODOMETRY covariance"), approach_tolerance_m=0.05,
                        approach_max_speed_m_s=0.1, release_tolerance_m=0.01, release_max_speed_m_s=0.05,
                        placement_tolerance_m=0.03, k_sigma=2.0)
    plan = simple_placement_plan((0.4, 0.2, 0.4))
    m = build_mission(plan, plan.p_world[0] + (0.0, 0.0, 0.35), landed=False)
    release = next(g for g in mission_gates(m, wide, **WAITS) if g.name == "release")
    assert release.tolerance_m == pytest.approx(0.014) and release.wait_s == 4.0 and release.dwell.dwell_s == 0.3
