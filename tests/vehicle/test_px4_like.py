"""The simulated vehicle answering like stock PX4 where issue 12 found it differs (gripper
IN_PROGRESS then ACCEPTED, takeoff ramp, a GPS-grade estimate), and the executor's answers to that."""
from __future__ import annotations

import numpy as np
import pytest

from vehicle.demo_plan import simple_placement_plan
from vehicle.status import VehicleStatus

pytestmark = pytest.mark.timeout(90)

P_STAR = (0.4, 0.2, 0.4)


async def test_gripper_in_progress_then_accepted_release_instant_is_the_acceptance(sim_factory, executor_factory):
    sim = sim_factory("--start", "hover", "--gripper-delay", "1.07")
    ex = await executor_factory(sim_factory.port)
    plan = simple_placement_plan(P_STAR)
    res = await ex.execute(plan)
    assert res.status == VehicleStatus.DONE, res.message
    g = res.gripper
    assert g["in_progress_after_s"] is not None and g["in_progress_after_s"] < 0.3
    assert 1.0 <= g["accepted_after_s"] <= 1.6, g
    states = [e.state for e in ex.bus.log if e.kind == "gripper"]
    assert states == ["sent", "in_progress", "accepted"], states
    # the vehicle held at the release point while the gripper worked: still within the gate there
    rel = sim.event("released")
    err = np.asarray(rel["p_gripper_world"]) - plan.release_p_world
    assert np.linalg.norm(err) <= 0.03, err
    assert res.release_t_s == pytest.approx(g["accepted_t_s"])


async def test_gripper_denied_after_in_progress_retracts_and_reports(sim_factory, executor_factory):
    sim = sim_factory("--start", "hover", "--gripper-deny")
    ex = await executor_factory(sim_factory.port)
    res = await ex.execute(simple_placement_plan(P_STAR))
    assert res.status == VehicleStatus.GRIPPER_FAILED and "DENIED" in res.message, res.message
    assert "retract" in res.phases and ex.flight_mode == "HOLD"
    assert sim.event("released") is None and res.release_p_world is None


async def test_takeoff_waits_for_the_ramp_and_the_altitude(sim_factory, executor_factory):
    sim = sim_factory("--start", "landed", "--takeoff-ramp", "3.0")
    ex = await executor_factory(sim_factory.port)
    plan = simple_placement_plan((0.4, 0.2, 0.3), start_world=(0.0, 0.0, 1.2))
    res = await ex.execute(plan)
    assert res.status == VehicleStatus.DONE, res.message
    assert res.phases[:4] == ["health", "arm", "offboard", "takeoff"]
    assert res.max_tracking_error_m < 0.15


async def test_gps_grade_estimate_refused_before_arming(sim_factory, executor_factory):
    sim = sim_factory("--start", "landed", "--estimate-noise", "0.3")
    ex = await executor_factory(sim_factory.port)
    res = await ex.execute(simple_placement_plan(P_STAR, start_world=(0.0, 0.0, 1.5)))
    assert res.status == VehicleStatus.POSITION_QUALITY, res.message
    for words in ("motion capture", "VIO", "RTK", "Nothing was armed"):
        assert words in res.message
    assert res.setpoints_sent == 0
    assert res.gates["worst_release_error_m"] > 0.03 and res.position_quality["sigma_xy_m"] >= 0.2
    sim.stop()
    assert "armed" not in [e["event"] for e in sim.events()]


async def test_gates_follow_the_covariance_and_show_in_the_result(sim_factory, executor_factory):
    sim = sim_factory("--start", "hover", "--estimate-noise", "0.007")
    ex = await executor_factory(sim_factory.port)
    res = await ex.execute(simple_placement_plan(P_STAR))
    g = res.gates
    # 2 sigma of 7 mm is above the 1 cm release gate: it widens to it, and the release still fits 3 cm
    assert g["k_sigma"] == 2.0 and g["sigma_xy_m"] == pytest.approx(0.007, abs=1e-4)
    assert g["release_tolerance_m"] == pytest.approx(0.014, abs=1e-3)
    assert g["worst_release_error_m"] <= 0.03
    assert res.status == VehicleStatus.DONE, res.message


async def test_landed_estimate_drift_does_not_trip_the_fence(sim_factory, executor_factory):
    """Issue 12, item 4: a landed EKF height off by decimetres must not fail the fence floor."""
    from vehicle.safety import Geofence
    sim = sim_factory("--start", "landed", "--estimate-noise", "0.3")
    ex = await executor_factory(sim_factory.port, geofence=Geofence((-3, -3, -0.1), (3, 3, 3)),
                                require_position_quality=False)
    ex.abort("test: stop right after the checks")  # reset by execute(); set again below
    plan = simple_placement_plan((0.4, 0.2, 0.3), start_world=(0.0, 0.0, 1.2))
    import asyncio
    task = asyncio.create_task(ex.execute(plan))
    while "arm" not in ex.phases and not task.done():
        await asyncio.sleep(0.01)
    ex.abort("test: checks passed")
    res = await task
    assert res.status != VehicleStatus.GEOFENCE_VIOLATION, res.message
