"""The trajectory carries the gripper's yaw (issue #23): it turns during the transit only, rate-,
acceleration- and jerk-limited with the motion; PLAN.json has it per sample."""
import json

import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.plan import PlanConfig, plan_top_down
from pipeline.trajectory import Trajectory

from .test_plan import _flat

P_STAR = np.array([1.5, 0.3, 0.75])


@pytest.mark.parametrize("start, turn", [((0.0, 0.0, 2.0), 67.5), ((0.0, 0.0, 2.0), -170.0),
                                         ((1.5, 0.3, 1.32), 35.0)])   # the last one: already at the approach pose
def test_yaw_turns_in_the_transit_only_within_its_limits(start, turn):
    cfg = PlanConfig()
    tr = plan_top_down(P_STAR, 0.035, _flat(), cfg, start_p_world=start, yaw_deg=90.0 + turn,
                       start_yaw_deg=90.0).trajectory
    y, ph = tr.yaw_deg, np.array(tr.phase)
    assert y[0] == pytest.approx(90.0) and y[-1] == pytest.approx(90.0 + turn, abs=1e-6)
    assert np.ptp(y[ph != "transit"]) == pytest.approx(0.0, abs=1e-9)         # never in descent / release / climb
    assert tr.release_yaw_deg == pytest.approx(90.0 + turn, abs=1e-6)
    rate = np.diff(y) / np.diff(tr.t_s)
    assert np.abs(rate).max() <= cfg.yaw_rate_max_dps * 1.001
    acc = np.diff(rate) / np.diff(tr.t_s)[1:]
    assert np.abs(acc).max() <= cfg.yaw_acc_max_dps2 * 1.05
    # the descent is still vertical and the transit still straight (phase-synchronised)
    d = tr.p_world[ph == "descent"]
    assert np.ptp(d[:, 0]) < 1e-6 and np.ptp(d[:, 1]) < 1e-6
    t = tr.p_world[ph == "transit"]
    if np.linalg.norm(t[-1] - t[0]) > 0.01:
        u = (t[-1] - t[0]) / np.linalg.norm(t[-1] - t[0])
        off = (t - t[0]) - np.outer((t - t[0]) @ u, u)
        assert np.abs(off).max() < 1e-6


def test_turn_goes_the_short_way_round():
    tr = plan_top_down(P_STAR, 0.035, _flat(), yaw_deg=-100.0, start_yaw_deg=170.0).trajectory
    assert tr.yaw_deg[-1] - tr.yaw_deg[0] == pytest.approx(90.0)   # 170 -> 260 (= -100), not -270


def test_no_turn_keeps_todays_timing():
    a = plan_top_down(P_STAR, 0.035, _flat()).trajectory
    b = plan_top_down(P_STAR, 0.035, _flat(), yaw_deg=90.0, start_yaw_deg=90.0).trajectory
    np.testing.assert_array_equal(a.t_s, b.t_s)
    np.testing.assert_array_equal(a.p_world, b.p_world)
    assert a.yaw_deg is None and np.all(b.yaw_deg == 90.0)
    assert "yaw_deg" not in a.to_json()[0] and "release_yaw_deg" not in a.plan_json()


def test_plan_json_round_trips_the_yaw():
    tr = plan_top_down(P_STAR, 0.035, _flat(), yaw_deg=150.0, start_yaw_deg=90.0).trajectory
    doc = json.loads(json.dumps(tr.plan_json()))
    assert doc["release_yaw_deg"] == pytest.approx(150.0) and all("yaw_deg" in s for s in doc["trajectory"])
    back = Trajectory.from_plan_json(doc)
    np.testing.assert_allclose(back.yaw_deg, tr.yaw_deg, atol=1e-4)
    del doc["trajectory"][3]["yaw_deg"]
    with pytest.raises(InputError, match="yaw_deg"):
        Trajectory.from_plan_json(doc)


def test_placement_json_names_the_yaw_and_the_plan_flies_it():
    from pipeline.bench.generate import generate_task
    from pipeline.place import place_task

    from .helpers import gt_pixel
    task = generate_task(101, 0, "orientation")
    res = place_task(task, pixel=gt_pixel(task))
    doc = json.loads(json.dumps(res.to_json()))
    rf = doc["refinement"]
    assert doc["status"] == "ok" and rf["yaw_reason"] in ("turned_to_fit", "aligned_with_container")
    assert rf["yaw_deg"] == pytest.approx((90.0 + rf["turn_deg"] + 180) % 360 - 180, abs=1e-3)
    assert (doc["release_yaw_deg"] - rf["yaw_deg"]) % 360 == pytest.approx(0.0, abs=1e-3)
    assert doc["trajectory"][0]["yaw_deg"] == pytest.approx(90.0)


def test_a_turned_plan_that_returns_to_its_viewpoint_turns_back_on_the_way():
    """return_to_start (a captured scene's plan: the fixed camera looks again from where it captured):
    the way back retraces the transit and turns the yaw back, so the camera sees what it saw."""
    start = np.array([0.5, -0.4, 1.9])
    cfg = PlanConfig(return_to_start=True)
    plan = plan_top_down(P_STAR, 0.035, _flat(), cfg, start_p_world=start, yaw_deg=140.0, start_yaw_deg=90.0)
    tr = plan.trajectory
    ph = np.asarray(tr.phase)
    assert plan.returns_to_start and ph[-1] == "retract"
    np.testing.assert_allclose(tr.p_world[-1], start, atol=1e-6)          # back at the viewpoint...
    assert tr.yaw_deg[-1] == pytest.approx(90.0, abs=1e-6)               # ...facing as it captured
    at_release = (ph == "descent") | (ph == "release")
    assert np.ptp(tr.yaw_deg[at_release]) < 1e-9 and tr.yaw_deg[at_release][0] == pytest.approx(140.0, abs=1e-6)
    assert tr.release_yaw_deg == pytest.approx(140.0, abs=1e-6)
    # the turn back happens on the way back (retract beyond the climb), within the yaw rate
    dy = np.abs(np.diff(tr.yaw_deg)) / np.diff(tr.t_s)
    assert dy.max() <= cfg.yaw_rate_max_dps * 1.01
    assert np.all(np.isfinite(tr.p_world)) and len(tr.t_s) == len(tr.yaw_deg)
