import numpy as np
import pytest

from pipeline.errors import Status, StageFailure
from pipeline.plan import PlanConfig, plan_top_down
from pipeline.scene_model import HeightMap
from pipeline.trajectory import Trajectory


def _flat(z=0.75, walls=()):
    """A 4 m x 4 m table height map at 1 cm; walls = (x0, x1, y0, y1, top) boxes."""
    n = 400
    h = np.full((n, n), z, np.float32)
    hm = HeightMap(x0=-1.0, y0=-2.0, cell_m=0.01, height=h, count=np.ones((n, n), np.int32))
    for x0, x1, y0, y1, top in walls:
        ix0, iy0 = hm.cell_of(x0, y0)
        ix1, iy1 = hm.cell_of(x1, y1)
        h[iy0:iy1 + 1, ix0:ix1 + 1] = top
    return hm


def _check_limits(tr: Trajectory, cfg: PlanConfig):
    v = np.linalg.norm(tr.v_world, axis=1)
    assert v.max() <= np.sqrt(3) * cfg.v_max + 1e-6
    desc = np.array([p == "descent" for p in tr.phase])
    assert np.abs(tr.v_world[desc]).max() <= cfg.v_descent + 1e-6
    # finite-difference acceleration stays within the per-axis limit (with sampling slack)
    a = np.diff(tr.v_world, axis=0) / np.diff(tr.t_s)[:, None]
    assert np.abs(a).max() <= cfg.a_max * 1.05


def test_top_down_phases_vertical_descent_and_release_height():
    cfg = PlanConfig()
    p_star = np.array([1.5, 0.3, 0.75])
    plan = plan_top_down(p_star, 0.035, _flat(), cfg)
    tr = plan.trajectory
    phases = [p for i, p in enumerate(tr.phase) if i == 0 or tr.phase[i - 1] != p]
    assert phases == ["transit", "descent", "release", "retract"]
    np.testing.assert_allclose(tr.p_world[0], cfg.start_p_world)
    expected_release = p_star + [0, 0, 0.035 + cfg.release_delta_m]
    np.testing.assert_allclose(tr.release_p_world, expected_release)
    p_rel, _, ph = tr.sample(tr.t_release_s)
    np.testing.assert_allclose(p_rel, expected_release, atol=1e-6)
    for name in ("descent", "release", "retract"):
        sel = np.array([p == name for p in tr.phase])
        np.testing.assert_allclose(tr.p_world[sel, :2], np.tile(p_star[:2], (sel.sum(), 1)), atol=1e-6)
    desc = tr.p_world[np.array([p == "descent" for p in tr.phase]), 2]
    assert np.all(np.diff(desc) <= 1e-9) and desc[0] == pytest.approx(expected_release[2] + cfg.h_offset_m)
    _check_limits(tr, cfg)
    assert plan.planner == "direct"


def test_a_wall_between_start_and_goal_is_avoided_with_ompl():
    cfg = PlanConfig(start_p_world=(0.0, 0.0, 1.2))
    wall = (0.6, 0.7, -1.5, 1.5, 1.9)          # a 1.9 m tall partition across the way
    hm = _flat(walls=[wall])
    plan = plan_top_down(np.array([1.5, 0.0, 0.75]), 0.035, hm, cfg)
    assert plan.planner == "ompl-rrtconnect"
    tr = plan.trajectory
    # every sample of the whole trajectory keeps the payload column clear of the partition
    near = np.abs(tr.p_world[:, 0] - 0.65) < 0.05 + cfg.body_radius_m + cfg.clearance_m
    assert np.all(tr.p_world[near, 2] - 0.035 - cfg.clearance_m > 1.9 - 1e-6)
    _check_limits(tr, cfg)


def test_enclosed_goal_fails_to_plan_with_a_message():
    box = [(1.0, 2.0, -0.6, -0.5, 9.9), (1.0, 2.0, 0.5, 0.6, 9.9), (1.0, 1.1, -0.6, 0.6, 9.9), (1.9, 2.0, -0.6, 0.6, 9.9)]
    with pytest.raises(StageFailure) as e:
        plan_top_down(np.array([1.5, 0.0, 0.75]), 0.035, _flat(walls=box), PlanConfig(planner_time_s=0.2))
    assert e.value.status == Status.PLAN_FAILED


def test_tall_object_beside_the_release_point_blocks_the_body():
    tall = (1.6, 1.7, -0.05, 0.05, 1.5)
    with pytest.raises(StageFailure) as e:
        plan_top_down(np.array([1.5, 0.0, 0.75]), 0.035, _flat(walls=[tall]))
    assert e.value.status == Status.PLAN_FAILED
    assert "vehicle body" in e.value.message


def test_trajectory_json_round_trip():
    plan = plan_top_down(np.array([1.5, 0.3, 0.75]), 0.035, _flat())
    doc = plan.trajectory.plan_json()
    back = Trajectory.from_plan_json(doc)
    np.testing.assert_allclose(back.p_world, plan.trajectory.p_world, atol=1e-4)
    assert back.phase == plan.trajectory.phase
    assert back.t_release_s == pytest.approx(plan.trajectory.t_release_s, abs=1e-4)
