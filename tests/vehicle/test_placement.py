"""Full simulated placements: MAVSDK against the simulated PX4 over UDP on 127.0.0.1."""
from __future__ import annotations

import numpy as np
import pytest

from vehicle.demo_plan import simple_placement_plan
from vehicle.status import VehicleStatus

pytestmark = pytest.mark.timeout(90)

P_STAR = (0.6, 0.3, 0.4)


async def test_full_placement_from_hover(sim_factory, executor_factory):
    sim = sim_factory("--start", "hover")
    ex = await executor_factory(sim_factory.port)
    plan = simple_placement_plan(P_STAR)
    kinds: list[str] = []

    async def consume():
        async for ev in ex.events():  # the console's view: an async stream of typed events
            kinds.append(ev.kind)
            assert isinstance(ev.to_dict(), dict)
            if ev.kind == "outcome":
                return

    import asyncio
    consumer = asyncio.create_task(consume())
    await asyncio.sleep(0)
    res = await ex.execute(plan)
    await asyncio.wait_for(consumer, 2.0)
    assert res.status == VehicleStatus.DONE, res.message
    assert {"phase", "position", "velocity", "flight_mode", "battery", "setpoint_rate", "tracking_error",
            "release", "outcome"} <= set(kinds), set(kinds)
    rel = sim.event("released")
    assert rel is not None, "the sim never saw the gripper open"
    err = np.asarray(rel["p_gripper_world"]) - plan.release_p_world
    assert np.hypot(err[0], err[1]) <= 0.03 and abs(err[2]) <= 0.03, err
    assert res.release_error_m is not None and res.release_error_m <= 0.03
    assert res.phases[:2] == ["offboard", "transit"] and {"descent", "release", "retract", "hold"} <= set(res.phases)
    # left holding above the placement, still armed, not in offboard
    assert ex.flight_mode == "HOLD" and ex.armed
    assert np.linalg.norm(ex.p_body_world - (plan.p_world[-1] + [0, 0, 0.35])) < 0.1
    # the object came to rest on the floor under the release point (no scene given)
    assert rel["rest_p_world"][2] == pytest.approx(0.0)


async def test_full_placement_from_landed_takes_off_first(sim_factory, executor_factory):
    sim = sim_factory("--start", "landed")
    ex = await executor_factory(sim_factory.port)
    plan = simple_placement_plan((0.4, 0.2, 0.3), start_world=(0.0, 0.0, 1.2))
    res = await ex.execute(plan)
    assert res.status == VehicleStatus.DONE, res.message
    assert res.phases[:4] == ["health", "arm", "offboard", "takeoff"]
    rel = sim.event("released")
    err = np.asarray(rel["p_gripper_world"]) - plan.release_p_world
    assert np.hypot(err[0], err[1]) <= 0.03 and abs(err[2]) <= 0.03, err
    assert ex.flight_mode == "HOLD" and ex.armed


async def test_connect_alone_arms_and_moves_nothing(sim_factory, executor_factory):
    import asyncio
    sim = sim_factory("--start", "landed")
    ex = await executor_factory(sim_factory.port)
    await asyncio.sleep(2.0)
    assert ex.p_body_world is not None and ex.armed is False  # telemetry flows
    sim.stop()
    names = [e["event"] for e in sim.events()]
    assert "armed" not in names and "mode" not in names
    assert sim.event("stopped")["setpoints"] == 0


async def test_far_from_plan_start_moves_there_first(sim_factory, executor_factory):
    sim = sim_factory("--start", "hover")  # hovering with the gripper at (0, 0, 2)
    ex = await executor_factory(sim_factory.port)
    plan = simple_placement_plan((0.7, 0.2, 1.0), start_world=(0.7, 0.0, 1.8))
    res = await ex.execute(plan)
    assert res.status == VehicleStatus.DONE, res.message
    assert res.phases[:3] == ["offboard", "approach", "transit"]
    rel = sim.event("released")
    assert np.linalg.norm(np.asarray(rel["p_gripper_world"]) - plan.release_p_world) <= 0.03


async def test_acceleration_feedforward_reaches_the_vehicle_when_enabled(sim_factory, executor_factory):
    sim = sim_factory("--start", "hover")
    ex = await executor_factory(sim_factory.port, acceleration_feedforward=True)
    plan = simple_placement_plan(P_STAR)
    res = await ex.execute(plan)
    assert res.status == VehicleStatus.DONE, res.message
    ev = sim.event("accel_ff")
    assert ev is not None, "no acceleration feed-forward arrived at the vehicle"
    assert 0.01 < np.linalg.norm(ev["a_ned"]) <= 2.0  # the plan's own accelerations, not noise or a blow-up


def test_mission_acceleration_is_the_slope_of_its_velocity():
    from vehicle.mission import build_mission
    plan = simple_placement_plan(P_STAR)
    m = build_mission(plan, plan.p_world[0] + [0.0, 0.0, 0.35], landed=False)
    ts = np.linspace(m.t_s[0] + 0.01, m.t_s[-1] - 0.01, 400)
    a = np.array([m.acceleration(t) for t in ts])
    v = np.array([m.sample(t)[1] for t in ts])
    # integrating the feed-forward acceleration gives back the velocity profile
    v_int = v[0] + np.concatenate([[np.zeros(3)], np.cumsum(0.5 * (a[1:] + a[:-1]) * np.diff(ts)[:, None], axis=0)])
    assert np.max(np.abs(v_int - v)) < 0.02
    assert np.max(np.abs(a)) > 0.1  # the plan does accelerate
    assert np.array_equal(m.acceleration(m.t_s[-1] + 1.0), np.zeros(3))
