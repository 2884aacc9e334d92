"""Safety behaviours against the simulated PX4 over UDP (MAVSDK for real, no mocks)."""
from __future__ import annotations

import asyncio
import time

import numpy as np
import pytest

from vehicle.demo_plan import simple_placement_plan
from vehicle.events import LinkEvent
from vehicle.safety import Geofence
from vehicle.status import VehicleStatus

from .conftest import StallingSend

pytestmark = pytest.mark.timeout(90)

P_STAR = (0.4, 0.2, 0.4)


async def wait_phase(ex, name: str, timeout_s: float = 30.0) -> None:
    t_end = time.monotonic() + timeout_s
    while name not in ex.phases:
        assert time.monotonic() < t_end, f"phase {name!r} never reached; phases {ex.phases}"
        await asyncio.sleep(0.02)


async def test_plan_outside_fence_is_refused_before_anything_moves(sim_factory, executor_factory):
    sim = sim_factory("--start", "landed")
    ex = await executor_factory(sim_factory.port, geofence=Geofence((-1, -1, -0.1), (1, 1, 3)))
    res = await ex.execute(simple_placement_plan((1.5, 0.0, 0.4)))
    assert res.status == VehicleStatus.GEOFENCE_VIOLATION and "geofence" in res.message
    assert res.setpoints_sent == 0
    await asyncio.sleep(0.5)
    sim.stop()
    assert "armed" not in [e["event"] for e in sim.events()]
    assert sim.event("stopped")["setpoints"] == 0


async def test_takeoff_leaving_fence_refused(sim_factory, executor_factory):
    """The fence check covers the takeoff/approach the executor adds, not only the plan."""
    sim = sim_factory("--start", "landed")
    # home outside the fence in x: the vertical takeoff at home would leave it
    from vehicle.frames import home_pose
    ex = await executor_factory(sim_factory.port, geofence=Geofence((-0.5, -2, -0.1), (2, 2, 3)),
                                T_world_home=home_pose((-1.0, 0.0, 0.0)))
    res = await ex.execute(simple_placement_plan(P_STAR))
    assert res.status == VehicleStatus.GEOFENCE_VIOLATION and "takeoff" in res.message
    sim.stop()
    assert "armed" not in [e["event"] for e in sim.events()]


async def test_abort_during_descent_holds(sim_factory, executor_factory):
    sim = sim_factory("--start", "hover")
    ex = await executor_factory(sim_factory.port)
    plan = simple_placement_plan(P_STAR)
    task = asyncio.create_task(ex.execute(plan))
    await wait_phase(ex, "descent")
    await asyncio.sleep(0.3)
    z_abort = ex.p_body_world[2]
    ex.abort("test abort")
    res = await task
    assert res.status == VehicleStatus.ABORTED and "test abort" in res.message
    assert sim.event("released") is None
    assert ex.flight_mode == "HOLD"
    # stopped the descent: still well above the release height, near where the abort came
    assert abs(ex.p_body_world[2] - z_abort) < 0.1
    assert ex.p_body_world[2] - 0.35 > plan.release_p_world[2] + 0.1


async def test_abort_climb_goes_to_safe_altitude(sim_factory, executor_factory):
    sim = sim_factory("--start", "hover")
    ex = await executor_factory(sim_factory.port, abort_action="climb", safe_z_world=1.4)
    task = asyncio.create_task(ex.execute(simple_placement_plan(P_STAR)))
    await wait_phase(ex, "descent")
    ex.abort()
    res = await task
    assert res.status == VehicleStatus.ABORTED
    assert sim.event("released") is None
    assert ex.p_body_world[2] - 0.35 > 1.3 and ex.flight_mode == "HOLD"


async def test_link_loss_mid_descent_reported_within_1s_and_no_resume(sim_factory, executor_factory):
    sim = sim_factory("--start", "hover")
    ex = await executor_factory(sim_factory.port)
    task = asyncio.create_task(ex.execute(simple_placement_plan(P_STAR)))
    await wait_phase(ex, "descent")
    sim.kill()
    t_kill = time.monotonic()
    res = await asyncio.wait_for(task, 5.0)
    assert res.status == VehicleStatus.LINK_LOST
    lost = next(e for e in ex.bus.log if isinstance(e, LinkEvent) and not e.ok)
    assert lost.t_s - t_kill <= 1.0, f"link loss reported {lost.t_s - t_kill:.2f} s after the vehicle died"
    # the vehicle comes back on the same port: telemetry resumes, but nothing is commanded
    sim2 = sim_factory("--start", "hover", port_=sim_factory.port)
    await asyncio.sleep(2.5)
    assert any(isinstance(e, LinkEvent) and e.ok for e in ex.bus.log)
    sim2.stop()
    assert sim2.event("stopped")["setpoints"] == 0
    assert all(e["event"] != "mode" for e in sim2.events())


async def test_setpoint_stall_detected_at_the_vehicle_within_half_a_second(sim_factory, executor_factory):
    """The failure seen on PX4 (issue 12): every send call returns, nothing reaches the vehicle
    (MAVSDK's own resend of the last setpoint goes on). The vehicle's echo of the setpoint stops
    changing; the executor must see that within 0.5 s, put the vehicle in Hold and say so."""
    from vehicle.events import SetpointStallEvent
    sim = sim_factory("--start", "hover")
    send = StallingSend()
    ex = await executor_factory(sim_factory.port, wrap_send=send.wrap)
    task = asyncio.create_task(ex.execute(simple_placement_plan(P_STAR)))
    await wait_phase(ex, "descent")
    send.stall()  # the send calls go on "succeeding", nothing is sent
    t_stall = time.monotonic()
    res = await asyncio.wait_for(task, 6.0)
    assert res.status == VehicleStatus.SETPOINT_STALL, res.message
    stall = next(e for e in ex.bus.log if isinstance(e, SetpointStallEvent))
    # the last setpoint that got out may have left up to one period before the stall
    assert stall.t_s - t_stall <= 0.5 + 0.1, f"stall seen {stall.t_s - t_stall:.2f} s after it began"
    assert "send calls" in res.message and res.setpoints_sent > res.setpoints_seen_at_vehicle and send.dropped > 0
    assert ex.flight_mode == "HOLD" and ex.armed
    assert sim.event("offboard_lost") is None  # held by the executor, before PX4's own 1 s failsafe
    assert sim.event("released") is None


async def test_tracking_error_in_descent_aborts_and_climbs(sim_factory, executor_factory):
    # a strong gust once the gripper is below 0.7 m (mid-descent) pushes the vehicle off the line
    sim = sim_factory("--start", "hover", "--gust", "8", "0", "0", "--gust-below-z", "0.7")
    ex = await executor_factory(sim_factory.port, tracking_error_max_m=0.1, safe_z_world=1.2)
    res = await ex.execute(simple_placement_plan(P_STAR))
    assert res.status == VehicleStatus.TRACKING_ERROR, res.message
    assert res.max_tracking_error_m > 0.1
    assert sim.event("released") is None
    assert "abort" in res.phases and ex.flight_mode == "HOLD"
    assert ex.p_body_world[2] - 0.35 > 1.1


async def test_offboard_refused_leaves_vehicle_disarmed_on_ground(sim_factory, executor_factory):
    sim = sim_factory("--start", "landed", "--refuse-offboard")
    ex = await executor_factory(sim_factory.port)
    res = await ex.execute(simple_placement_plan(P_STAR))
    assert res.status == VehicleStatus.OFFBOARD_REFUSED and "COMMAND_DENIED" in res.message
    await asyncio.sleep(0.6)
    assert ex.armed is False
    assert [e["armed"] for e in sim.events() if e["event"] == "armed"] == [True, False]


async def test_offboard_refused_in_air_leaves_it_holding(sim_factory, executor_factory):
    sim = sim_factory("--start", "hover", "--refuse-offboard")
    ex = await executor_factory(sim_factory.port)
    res = await ex.execute(simple_placement_plan(P_STAR))
    assert res.status == VehicleStatus.OFFBOARD_REFUSED
    assert ex.armed and ex.flight_mode == "HOLD"
    assert np.linalg.norm(ex.p_body_world - [0, 0, 2.35]) < 0.1


async def test_arming_denied(sim_factory, executor_factory):
    sim = sim_factory("--start", "landed", "--deny-arming")
    ex = await executor_factory(sim_factory.port)
    res = await ex.execute(simple_placement_plan(P_STAR))
    assert res.status == VehicleStatus.ARMING_DENIED and "pre-arm" in res.message
    assert sim.event("armed") is None and ex.armed is False


async def test_gripper_command_timeout_retracts_and_holds(sim_factory, executor_factory):
    sim = sim_factory("--start", "hover", "--ignore-command", "211")
    ex = await executor_factory(sim_factory.port, command_timeout_s=3.0)
    res = await ex.execute(simple_placement_plan(P_STAR))
    assert res.status == VehicleStatus.GRIPPER_FAILED, res.message
    assert "retract" in res.phases and ex.flight_mode == "HOLD"
    assert sim.event("released") is None
