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


@pytest.mark.parametrize("gap_m, flies", [(0.27, False), (0.30, True), (0.40, True)])
def test_the_body_check_at_release_is_the_rotor_disk_and_its_margin(gap_m, flies):
    """A monitor (50 cm above the table) gap_m beside the release point: inside the rotor disk plus
    its 3 cm margin it refuses, outside it the vehicle descends (the pooled check refused 30 cm)."""
    cfg = PlanConfig()
    p_star = np.array([1.5, 0.0, 0.75])
    monitor = (1.5 + gap_m + 0.001, 1.5 + gap_m + 0.05, -0.3, 0.3, 1.25)
    if flies:
        plan = plan_top_down(p_star, 0.035, _flat(walls=[monitor]), cfg)
        assert plan.release_p_world[2] + cfg.body_offset_m < 1.25   # the body is below the monitor's top
    else:
        with pytest.raises(StageFailure) as e:
            plan_top_down(p_star, 0.035, _flat(walls=[monitor]), cfg)
        assert e.value.status == Status.PLAN_FAILED
        assert "within 0.28 m" in e.value.message and "rotor disk" in e.value.message


def test_trajectory_json_round_trip():
    plan = plan_top_down(np.array([1.5, 0.3, 0.75]), 0.035, _flat())
    doc = plan.trajectory.plan_json()
    back = Trajectory.from_plan_json(doc)
    np.testing.assert_allclose(back.p_world, plan.trajectory.p_world, atol=1e-4)
    assert back.phase == plan.trajectory.phase
    assert back.t_release_s == pytest.approx(plan.trajectory.t_release_s, abs=1e-4)


def _seen_from_above(hm: HeightMap, hole_x=(0.8, 1.2), hole_y=(-10.0, 10.0)) -> HeightMap:
    """Give the flat map a top-down camera 8 m up over (1, 0) whose depth has no reading over
    hole_x x hole_y on the table (a black mat): every point whose ray ends there is unseen."""
    W = H = 400
    f = W / 2 * 7.25 / 6.0                      # the image spans +-6 m at the table
    hm.T_cam_world = np.array([[1.0, 0, 0, -1.0], [0, -1, 0, 0], [0, 0, -1, 8.0], [0, 0, 0, 1]])
    hm.K_free = np.array([[f, 0, (W - 1) / 2], [0, f, (H - 1) / 2], [0, 0, 1.0]])
    d = np.full((H, W), 8.0 - 0.75, np.float32)
    v, u = np.mgrid[0:H, 0:W]
    x = 1.0 + (u - (W - 1) / 2) * 7.25 / f
    y = -(v - (H - 1) / 2) * 7.25 / f
    d[(x >= hole_x[0]) & (x <= hole_x[1]) & (y >= hole_y[0]) & (y <= hole_y[1])] = np.nan
    hm.free_depth_m = d
    return hm


def test_transit_goes_round_unseen_space_when_it_can():
    """Deliver 5 of #21: the straight transit crosses the column over a patch without depth; a path
    through space the camera saw free exists, so that one is flown and nothing is unseen."""
    hm = _seen_from_above(_flat(), hole_y=(-0.3, 0.3))
    cfg = PlanConfig(max_altitude_m=2.5)
    plan = plan_top_down(np.array([2.0, 0.0, 0.75]), 0.035, hm, cfg)
    assert plan.planner == "ompl-rrtconnect" and plan.unseen_transit_m == 0.0
    from pipeline.plan import _SeenChecker
    seen = _SeenChecker(hm, cfg, plan.grasp_offset_m)
    assert seen.unseen_length_m(list(plan.waypoints_world[:-2])) == 0.0


def test_transit_through_unseen_space_is_planned_and_reported():
    """A strip without depth across the whole view: every path crosses unseen space. The transit is
    still planned (as the height map allows), and the plan says how much of it is unseen."""
    hm = _seen_from_above(_flat())
    plan = plan_top_down(np.array([2.0, 0.0, 0.75]), 0.035, hm, PlanConfig(max_altitude_m=2.5))
    assert plan.planner == "direct"
    # the swept column (0.25 m rim) overlaps the 0.4 m strip for about 0.9 m of the 2 m transit
    assert 0.4 < plan.unseen_transit_m < 1.5
    # where: stretches on the transit line whose lengths add up to the reported figure (to a step)
    spans = plan.unseen_spans_world
    assert spans.shape[1:] == (2, 3) and len(spans) >= 1
    a, b = plan.waypoints_world[0], plan.waypoints_world[1]
    for p in spans.reshape(-1, 3):   # on the segment start -> approach
        t = np.dot(p - a, b - a) / np.dot(b - a, b - a)
        assert -1e-9 <= t <= 1 + 1e-9 and np.linalg.norm(a + t * (b - a) - p) < 1e-9
    total = float(np.linalg.norm(spans[:, 1] - spans[:, 0], axis=1).sum())
    assert abs(total - plan.unseen_transit_m) < 0.05
    # without visibility nothing is unseen
    plan0 = plan_top_down(np.array([2.0, 0.0, 0.75]), 0.035, _flat(), PlanConfig(max_altitude_m=2.5))
    assert plan0.unseen_transit_m == 0.0 and plan0.planner == "direct" and plan0.unseen_spans_world.shape == (0, 2, 3)
