"""Pure parts: frame conversions, fence/speed checks, mission building, ground model and drop."""
from __future__ import annotations

import numpy as np
import pytest

from pipeline.geometry import CameraIntrinsics, RGBDFrame, look_at
from vehicle import frames
from vehicle.demo_plan import simple_placement_plan
from vehicle.executor import Executor, ExecutorConfig
from vehicle.mission import build_mission, straight_move
from vehicle.safety import Geofence, VehicleError, check_fence, check_speed
from vehicle.sim.outcome import GroundModel, drop
from vehicle.status import VehicleStatus


def test_enu_ned_convention_and_round_trip():
    # world x (east) -> NED y, world y (north) -> NED x, world z (up) -> -NED z
    assert np.allclose(frames.world_to_ned([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])
    assert np.allclose(frames.vel_world_to_ned([0.1, -0.2, 0.3]), [-0.2, 0.1, -0.3])
    rng = np.random.default_rng(0)
    p = rng.normal(size=(50, 3))
    T = frames.home_pose((1.0, -2.0, 0.5), yaw_deg=30.0)
    assert np.allclose(frames.ned_to_world(frames.world_to_ned(p, T), T), p)
    assert np.allclose(frames.vel_ned_to_world(frames.vel_world_to_ned(p, T), T), p)
    # home offset: the home point itself is the NED origin
    assert np.allclose(frames.world_to_ned([1.0, -2.0, 0.5], T), 0.0)
    # a point 1 m along home's x (yawed 30 deg in world) is 1 m east in NED
    x_home = T[:3, 0] + T[:3, 3]
    assert np.allclose(frames.world_to_ned(x_home, T), [0.0, 1.0, 0.0], atol=1e-12)


def test_gripper_body_offset():
    assert np.allclose(frames.gripper_to_body([0.5, 0.5, 0.4]), [0.5, 0.5, 0.75])
    assert np.allclose(frames.body_to_gripper(frames.gripper_to_body([1, 2, 3])), [1, 2, 3])


def test_fence_refuses_plan_outside_before_anything():
    plan = simple_placement_plan((3.0, 0.0, 0.4))
    ex = Executor(ExecutorConfig(geofence=Geofence((-2, -2, -0.1), (2, 2, 4))))
    with pytest.raises(VehicleError) as e:
        ex.check_plan(plan)
    assert e.value.vehicle_status == VehicleStatus.GEOFENCE_VIOLATION
    assert "outside the box" in e.value.message
    # the body 0.35 m above the gripper can break a ceiling the gripper path respects
    with pytest.raises(VehicleError):
        check_fence(frames.gripper_to_body([[0, 0, 3.8]]), Geofence((-1, -1, 0), (1, 1, 4)), "body")


def test_speed_limit_checks_feedforward_and_implied_speed():
    t = np.array([0.0, 1.0])
    p = np.array([[0, 0, 2.0], [3.0, 0, 2.0]])
    with pytest.raises(VehicleError) as e:
        check_speed(t, p, np.zeros((2, 3)), 2.0, "plan")  # 3 m in 1 s although v_world says 0
    assert e.value.vehicle_status == VehicleStatus.SPEED_LIMIT
    check_speed(t, p * 0.5, np.zeros((2, 3)), 2.0, "plan")


def test_straight_move_profile_respects_limits():
    t, p, v = straight_move([0, 0, 0], [2.0, 0, 0], 0.5, 0.5)
    assert np.allclose(p[0], 0) and np.allclose(p[-1], [2, 0, 0])
    assert np.max(np.linalg.norm(v, axis=1)) <= 0.5 + 1e-9
    assert np.all(np.diff(t) > 0)


def test_mission_from_landed_adds_takeoff_and_approach():
    plan = simple_placement_plan((0.6, 0.3, 0.4))
    m = build_mission(plan, p_body_now_world=[1.0, -1.0, 0.0], landed=True)
    assert m.phase[0] == "takeoff" and "approach" in m.phase
    i_top = max(i for i, ph in enumerate(m.phase) if ph == "takeoff")
    assert np.allclose(m.p_body_world[i_top], [1.0, -1.0, 2.35])  # straight up at home xy
    # the release instant is shifted by the pre-plan segments and still lands on the release point
    p, _, ph = m.sample(m.t_release_s)
    assert ph == "release" and np.allclose(p + m.p_body_gripper, plan.release_p_world, atol=1e-6)
    # hovering at the start within tolerance: the plan as is
    m2 = build_mission(plan, [0.05, 0.0, 2.35], landed=False)
    assert m2.phase[0] == "transit" and m2.duration_s == pytest.approx(plan.duration_s)


def test_ground_model_and_drop():
    # a flat floor at z=0 and a 0.3 m high box top around (0.5, 0.5), seen by a camera 2 m above
    K = CameraIntrinsics(200.0, 200.0, 80.0, 60.0, 160, 120)
    T_world_cam = look_at([0.5, 0.5, 2.0], [0.5, 0.5, 0.0], up=(0, 1, 0))
    depth = np.full((120, 160), 2.0, np.float32)
    depth[50:70, 70:90] = 1.7  # the box top (pixels around the centre)
    frame = RGBDFrame(np.zeros((120, 160, 3), np.uint8), depth, K, T_world_cam)
    g = GroundModel.from_frame(frame, stride=1)
    assert g.height_at(0.5, 0.5) == pytest.approx(0.3, abs=1e-3)
    assert g.height_at(0.0, 0.1) == pytest.approx(0.0, abs=1e-3)
    assert g.height_at(50.0, 50.0) == 0.0  # unseen -> floor
    assert np.allclose(drop(g, [0.5, 0.5, 0.35]), [0.5, 0.5, 0.3], atol=1e-3)
    # released below a surface's top (inside its footprint edge): falls to what is under it
    assert drop(g, [0.0, 0.1, 0.05])[2] == pytest.approx(0.0, abs=1e-3)


def test_transit_is_time_stretched_to_the_speed_cap_and_the_rest_flown_as_planned():
    plan = simple_placement_plan((1.0, 0.5, 0.4))
    off = np.array([0.0, 0.0, -0.35])
    start = frames.gripper_to_body(plan.p_world[0], off)
    free = build_mission(plan, start, landed=False)
    capped = build_mission(plan, start, landed=False, transit_speed_max_m_s=0.3)
    tr = np.array([ph == "transit" for ph in capped.phase])
    peak_plan = float(np.max(np.linalg.norm(plan.v_world[[ph == "transit" for ph in plan.phase]], axis=1)))
    assert peak_plan > 0.3  # the cap bites on this plan
    # same path, slower: feed-forward and implied speed within the cap, the transit takes longer
    assert np.allclose(capped.p_body_world, free.p_body_world)
    assert np.max(np.linalg.norm(capped.v_world[tr], axis=1)) <= 0.3 + 1e-9
    dp = np.linalg.norm(np.diff(capped.p_body_world[tr], axis=0), axis=1) / np.diff(capped.t_s[tr])
    assert np.max(dp) <= 0.3 * 1.05
    extra = (capped.t_s[tr][-1] - capped.t_s[tr][0]) - (free.t_s[tr][-1] - free.t_s[tr][0])
    assert extra > 0.5
    # descent and release keep their own timing, shifted by the added time
    assert capped.t_release_s == pytest.approx(free.t_release_s + extra, abs=1e-6)
    assert capped.t_descent_s == pytest.approx(free.t_descent_s + extra, abs=1e-6)
    d_free, d_cap = free.t_s[~tr], capped.t_s[~tr]
    assert np.allclose(np.diff(d_free[d_free > free.t_descent_s]), np.diff(d_cap[d_cap > capped.t_descent_s]))
    # no cap (or a cap above the plan's speed) changes nothing
    same = build_mission(plan, start, landed=False, transit_speed_max_m_s=10.0)
    assert np.allclose(same.t_s, free.t_s) and same.t_release_s == free.t_release_s


def test_sitl_truth_undoes_px4s_truncation_of_the_integer_fields():
    from vehicle.pose.base import geodetic_to_ned
    from vehicle.pose.sources import _untruncate
    assert _untruncate(10) == 10.5 and _untruncate(-10) == -10.5 and _untruncate(0) == 0
    # PX4 casts lat/lon (1e-7 deg) to int, toward zero: without the half unit the fix is biased
    # ~5.6 mm south at SIH's latitude; with it the error is centred
    rng = np.random.default_rng(1)
    lat0, lon0 = 47.397743, 8.545594
    lat = lat0 + rng.uniform(0, 2e-6, 2000)
    q = np.trunc(lat * 1e7)
    raw = np.array([geodetic_to_ned(x * 1e-7, lon0, 0.0, lat0, lon0, 0.0)[0] for x in q])
    fixed = np.array([geodetic_to_ned(_untruncate(x) * 1e-7, lon0, 0.0, lat0, lon0, 0.0)[0] for x in q])
    true = np.array([geodetic_to_ned(x, lon0, 0.0, lat0, lon0, 0.0)[0] for x in lat])
    assert np.mean(raw - true) == pytest.approx(-0.0056, abs=0.0005)
    assert abs(np.mean(fixed - true)) < 0.0005
