"""The orientation category (issue #23): where it sits in a task set, its ground truth (allowed
long-axis directions measured on the true meshes), and how yaw enters the rows and PS."""
from types import SimpleNamespace

import numpy as np
import pytest

from pipeline.bench.generate import CATEGORIES, generate_task
from pipeline.bench.generate.orientation import ORIENTATION, allowed_axes, axis_error_deg
from pipeline.bench.generate.tasks import _category_of
from pipeline.bench.metrics import summarize
from pipeline.bench.render import SceneRenderer, box
from pipeline.bench.runner import yaw_fields


def test_orientation_tasks_come_after_todays_hundred():
    assert [_category_of(i, 100) for i in range(100)] == [c for c in CATEGORIES for _ in range(25)]
    cats = [_category_of(i, 125) for i in range(125)]
    assert cats[:100] == [_category_of(i, 100) for i in range(100)] and cats[100:] == [ORIENTATION] * 25


def test_orientation_task_needs_a_turn():
    t = generate_task(124, 0, ORIENTATION)
    reg = t.ground_truth["region"]
    assert axis_error_deg(reg["axis_deg"], reg["allowed_axis_deg"]) == 0.0   # along the corridor: allowed
    assert axis_error_deg(reg["object_axis_held_deg"], reg["allowed_axis_deg"]) > 10   # as held: not
    w = sum(hi - lo for lo, hi in reg["allowed_axis_deg"])
    assert 5 <= w <= 60, reg["allowed_axis_deg"]


def test_allowed_axes_of_a_slot_between_two_walls():
    """A 20 x 5 cm object between two walls 9 cm apart along x: allowed within asin((9-5-2*0.3)/20)-ish of 0."""
    parts = [box("floor", (-1, -1, -0.01), (1, 1, 0.0), (0.5, 0.5, 0.5)),
             box("w0", (-0.3, -0.065, 0.0), (0.3, -0.045, 0.05), (0.5, 0.5, 0.5)),
             box("w1", (-0.3, 0.045, 0.0), (0.3, 0.065, 0.05), (0.5, 0.5, 0.5))]
    allowed = allowed_axes(SceneRenderer(parts).scene, [0.0, 0.0, 0.0], (0.20, 0.05, 0.04))
    assert len(allowed) == 1
    lo, hi = allowed[0]
    half = (hi - lo) / 2
    assert (lo + hi) / 2 % 180 == pytest.approx(0.0, abs=1.0) or (lo + hi) / 2 % 180 == pytest.approx(180.0, abs=1.0)
    assert 5 <= half <= 11


def test_axis_error_wraps_at_180():
    assert axis_error_deg(178.0, [[170.0, 190.0]]) == 0.0 and axis_error_deg(5.0, [[170.0, 190.0]]) == 0.0
    assert axis_error_deg(20.0, [[170.0, 190.0]]) == pytest.approx(10.0)
    assert axis_error_deg(160.0, [[170.0, 190.0]]) == pytest.approx(10.0)


def _res(turn):
    return SimpleNamespace(refinement=SimpleNamespace(turn_deg=turn, yaw_deg=90.0 + turn))


REGION = {"allowed_axis_deg": [[50.0, 70.0]], "axis_deg": 60.0, "object_axis_held_deg": 0.0}


def test_rows_carry_yaw_only_for_tasks_with_allowed_yaws():
    assert yaw_fields(_res(0.0), {"type": "disk_xy"}) == {}
    f = yaw_fields(_res(62.0), REGION)
    assert f["yaw_ok"] and f["yaw_err_deg"] == 0.0 and f["axis_dev_deg"] == pytest.approx(2.0)
    f = yaw_fields(_res(0.0), REGION)
    assert not f["yaw_ok"] and f["yaw_err_deg"] == pytest.approx(50.0)
    assert yaw_fields(None, REGION)["yaw_ok"] is False


def test_ps_of_an_orientation_task_needs_the_yaw_too():
    def row(pe, turn):
        return {"task_id": "t", "category": ORIENTATION, "status": "ok", "loc_status": "ok", "pe_cm": pe,
                "timings_ms": {"total": 1.0}, **yaw_fields(_res(turn), REGION)}
    s = summarize([row(0.5, 60.0), row(0.5, 0.0), row(7.0, 60.0), {"task_id": "u", "status": "ok", "loc_status": "ok",
                                                                     "pe_cm": 1.0, "timings_ms": {}}])
    assert s["ps"] == 50.0                      # the first and the yaw-less row
    assert s["yaw_ok_pct"] == pytest.approx(200 / 3, abs=0.01) and s["yaw_err_max_deg"] == pytest.approx(50.0)
    assert np.isclose(s["yaw_err_mean_deg"], 50.0 / 3, atol=1e-3)
