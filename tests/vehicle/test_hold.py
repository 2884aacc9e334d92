"""The executor's rules at the descent and the release hold (vehicle/hold.py), each on its own."""
from __future__ import annotations

import numpy as np
import pytest

from vehicle.hold import Dwell, HoldTrim, WindowedVelocity, descent_tracking_error_m


def test_lag_above_a_descending_setpoint_is_not_tracking_error():
    assert descent_tracking_error_m([0.0, 0.0, 0.12]) == 0.0          # 12 cm above the plan: safe side
    assert descent_tracking_error_m([0.0, 0.0, -0.04]) == pytest.approx(0.04)  # below the plan counts
    assert descent_tracking_error_m([0.03, 0.04, 0.5]) == pytest.approx(0.05)  # horizontal always counts
    assert descent_tracking_error_m([0.03, 0.0, -0.04]) == pytest.approx(0.05)


def test_windowed_velocity_is_the_mean_over_the_window_only():
    w = WindowedVelocity(0.25)
    assert w.speed_m_s() == float("inf")  # nothing seen yet: never "still"
    rng = np.random.default_rng(0)
    # a still vehicle whose published velocity carries 4 cm/s of fast noise reads still
    for k in range(50):
        w.add(k * 0.05, rng.normal(0.0, 0.04, 3))
    assert w.speed_m_s() < 0.04
    # a steady 10 cm/s drift is seen within the window, and old samples leave it
    for k in range(50, 56):
        w.add(k * 0.05, [0.1, 0.0, 0.0])
    assert w.speed_m_s() == pytest.approx(0.1, abs=1e-9)


def test_hold_trim_removes_a_steady_offset_slowly_and_within_bounds():
    trim = HoldTrim(gain_per_s=0.2, max_m=0.05)
    offset = np.array([0.0, 0.0, -0.02])   # the autopilot leaves the vehicle 2 cm low at the hold
    dt = 0.05
    for _ in range(int(4.0 / dt)):         # the 4 s release wait; the loop answers the trim at once
        err = offset + trim.trim_world
        trim.update(err, dt, still=True)
    # the error decays as exp(-0.2 t): 2 cm -> ~0.9 cm after 4 s, never overshooting
    assert 0.0 < -(offset + trim.trim_world)[2] < 0.011
    assert trim.trim_world[2] > 0 and trim.trim_world[0] == 0.0
    # bounded per axis, and frozen while the vehicle moves
    big = HoldTrim(gain_per_s=0.2, max_m=0.05)
    for _ in range(1000):
        big.update([0.0, 0.3, 0.0], dt, still=True)
    assert big.trim_world[1] == pytest.approx(-0.05)
    before = big.trim_world.copy()
    big.update([0.0, -0.3, 0.0], dt, still=False)
    assert np.array_equal(big.trim_world, before)
    assert np.array_equal(HoldTrim(0.0, 0.05).update([0.1, 0.1, 0.1], dt, still=True), np.zeros(3))


def test_dwell_needs_the_condition_unbroken_for_its_time():
    d = Dwell(0.3)
    ticks = [(k * 0.05, ok) for k, ok in enumerate([True, True, True, False, True, True, True, True, True, True, True])]
    passed = [t for t, ok in ticks if d.update(t, ok)]
    # the break at 0.15 s restarts the clock: first pass 0.3 s after 0.20 s
    assert passed and passed[0] == pytest.approx(0.5)
    # no dwell: the first tick that meets it
    assert Dwell(0.0).update(1.0, True) and not Dwell(0.0).update(1.0, False)
