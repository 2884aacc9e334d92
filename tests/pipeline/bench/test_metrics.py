import numpy as np
import pytest

from pipeline.bench.metrics import by_category, in_region, pe_cm, stage_of, summarize


def row(tid, cat, status, pe, loc="ok", total=10.0):
    return {"task_id": tid, "category": cat, "status": status, "loc_status": loc, "pe_cm": pe,
            "timings_ms": {"localize": 1.0, "ground": 2.0, "total": total}}


def test_pe_cm_is_euclidean_in_cm():
    assert pe_cm([0, 0, 0], [0.03, 0.04, 0.0]) == pytest.approx(5.0)
    assert pe_cm(None, [0, 0, 0]) is None


def test_summary_hand_computed():
    rows = [row("a", "x", "ok", 1.0, total=10), row("b", "x", "ok", 3.0, total=20), row("c", "y", "ok", 6.0, total=30),
            row("d", "y", "no_marker", None, loc="no_marker", total=40)]
    s = summarize(rows)
    assert s["n"] == 4 and s["n_placed"] == 3
    assert s["mps"] == 75.0
    assert s["pe_mean_cm"] == pytest.approx(10 / 3, abs=1e-4)
    assert s["pe_median_cm"] == pytest.approx(3.0)
    assert s["pe_p90_cm"] == pytest.approx(float(np.percentile([1, 3, 6], 90)), abs=1e-4)
    assert s["ps"] == 50.0           # 1.0 and 3.0 succeed; 6.0 and the failure do not
    assert s["latency_ms_p50"] == pytest.approx(25.0)
    assert s["status_counts"] == {"no_marker": 1, "ok": 3}
    assert s["failures_by_stage"] == {"localization": 1}


def test_ps_threshold_is_inclusive():
    assert summarize([row("a", "x", "ok", 5.0)])["ps"] == 100.0
    assert summarize([row("a", "x", "ok", 5.0001)])["ps"] == 0.0


def test_stage_breakdown_uses_status_vocabulary():
    assert stage_of("no_depth") == "grounding"
    assert stage_of("no_collision_free_point") == "refinement"
    assert stage_of("plan_failed") == "planning"
    assert stage_of("ok") is None
    rows = [row("a", "x", "no_depth", None), row("b", "x", "plan_failed", None), row("c", "x", "off_surface", None)]
    assert summarize(rows)["failures_by_stage"] == {"grounding": 1, "refinement": 1, "planning": 1}


def test_by_category_and_empty():
    rows = [row("a", "x", "ok", 1.0), row("b", "y", "ok", 2.0)]
    c = by_category(rows)
    assert set(c) == {"x", "y"} and c["y"]["pe_mean_cm"] == 2.0
    e = summarize([])
    assert e["n"] == 0 and e["pe_mean_cm"] is None and e["ps"] == 0.0


def test_in_region():
    box = {"type": "box_xy", "xmin": 0, "ymin": 0, "xmax": 1, "ymax": 1, "exclude": [[0.4, 0.4, 0.6, 0.6]]}
    assert in_region([0.2, 0.2, 0], box) is True
    assert in_region([0.5, 0.5, 0], box) is False
    assert in_region([1.5, 0.5, 0], box) is False
    disk = {"type": "disk_xy", "cx": 0, "cy": 0, "r": 0.06}
    assert in_region([0.05, 0, 0], disk) is True and in_region([0.07, 0, 0], disk) is False
