"""A yawed placement (issue #23): world ENU yaw <-> PX4 NED yaw, the setpoint yaw that carries both the
plan's heading and the echo's sequence code, and a turned placement flown on the simulated vehicle
over real UDP (MAVSDK) - released within 3 cm and 3 deg of the plan, the drop keeping the yaw."""
from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.plan import plan_top_down
from pipeline.scene_model import HeightMap
from vehicle import frames
from vehicle.setpoints import encode_yaw_deg, yaw_code
from vehicle.status import VehicleStatus


@pytest.mark.parametrize("yaw_world, yaw_ned", [(90.0, 0.0), (0.0, 90.0), (180.0, -90.0), (-90.0, -180.0),
                                                 (135.0, -45.0), (45.0, 45.0)])
def test_world_enu_yaw_is_90_minus_ned_yaw_both_ways(yaw_world, yaw_ned):
    assert frames.yaw_world_to_ned_deg(yaw_world) == pytest.approx(yaw_ned)
    assert frames.yaw_ned_to_world_deg(yaw_ned) == pytest.approx(frames.wrap_deg(yaw_world))


def test_home_yaw_is_taken_off_first():
    T = frames.home_pose((1.0, 2.0, 0.0), yaw_deg=30.0)   # home's x (PX4 east) at world 30 deg
    assert frames.yaw_world_to_ned_deg(120.0, T) == pytest.approx(0.0)      # facing home's y = PX4 north
    assert frames.yaw_world_to_ned_deg(30.0, T) == pytest.approx(90.0)      # facing home's x = PX4 east
    for y in (-170.0, -20.0, 33.3, 179.0):
        assert frames.wrap_deg(frames.yaw_ned_to_world_deg(frames.yaw_world_to_ned_deg(y, T), T) - y) == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("yaw_ned", [0.0, 0.03, 12.34, -45.0, 179.97, -179.99, 90.0])
def test_setpoint_yaw_is_the_plans_to_within_0_12_deg_and_carries_the_code(yaw_ned):
    for seq in range(20):
        sent = encode_yaw_deg(yaw_ned, seq)
        assert abs(frames.wrap_deg(sent - yaw_ned)) <= 0.04 + 0.0725 + 1e-9   # quantum/2 + code + offset
        echoed = float(np.float32(math.radians(sent)))          # MAVLink carries float32 radians
        assert yaw_code(echoed) == seq % 8
        if abs(yaw_ned) > 0.04:   # (the code alone, 0 ... 0.07 deg, is never wrapped)
            assert yaw_code(echoed - 2 * math.pi) == seq % 8    # wrapped by a turn: the same code
    assert encode_yaw_deg(0.0, 3) == pytest.approx(0.03)         # no planned yaw: as before


def _floor(n=600):
    return HeightMap(x0=-3.0, y0=-3.0, cell_m=0.01, height=np.zeros((n, n), np.float32), count=np.ones((n, n), np.int32))


@pytest.mark.timeout(120)
async def test_yawed_placement_on_the_simulated_vehicle_releases_within_3cm_and_3deg(sim_factory, executor_factory):
    sim = sim_factory("--start", "hover")
    ex = await executor_factory(sim_factory.port)
    yaw_goal = 90.0 + 115.0   # turn +115 deg: a long object into a slot across its held direction
    plan = plan_top_down(np.array([0.6, 0.3, 0.0]), 0.035, _floor(), start_p_world=(0.0, 0.0, 2.0 - 0.35),
                         yaw_deg=yaw_goal, start_yaw_deg=90.0).trajectory
    res = await ex.execute(plan)
    assert res.status == VehicleStatus.DONE, res.message
    assert res.release_error_m is not None and res.release_error_m <= 0.03
    assert res.release_yaw_error_deg is not None and res.release_yaw_error_deg <= 3.0, res.to_json()
    rel = sim.event("released")
    print(f"released {res.release_error_m * 100:.2f} cm and {res.release_yaw_error_deg:.2f} deg from the plan; "
          f"rest yaw {rel['rest_yaw_world_deg']:.2f} deg (planned {frames.wrap_deg(yaw_goal):.2f})")
    assert abs(frames.wrap_deg(rel["rest_yaw_world_deg"] - yaw_goal)) <= 3.0     # the drop keeps the yaw
    err = np.asarray(rel["p_gripper_world"]) - plan.release_p_world
    assert np.linalg.norm(err) <= 0.03, err
    assert res.setpoint_measured_at == "vehicle" and res.setpoints_seen_at_vehicle > 100   # the echo kept working


def test_mission_holds_the_plans_first_yaw_through_takeoff_and_approach():
    from vehicle.mission import build_mission
    plan = plan_top_down(np.array([0.6, 0.3, 0.0]), 0.035, _floor(), start_p_world=(0.0, 0.0, 1.65),
                         yaw_deg=-80.0, start_yaw_deg=90.0).trajectory
    m = build_mission(plan, (2.0, 2.0, 0.0), landed=True)
    pre = np.array([ph in ("takeoff", "approach") for ph in m.phase])
    assert pre.any() and np.all(m.yaw_world_deg[pre] == 90.0)
    assert m.yaw_at(m.t_release_s) == pytest.approx(-80.0)    # the short way from 90: -170, not +190
    assert m.release_yaw_world_deg == pytest.approx(-80.0)
