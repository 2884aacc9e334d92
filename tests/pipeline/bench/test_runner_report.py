import json

import numpy as np
import pytest

from pipeline.bench.editsim import ARTIFACTS, evaluate_editsim, simulate, write_edits
from pipeline.bench.localizers import SimClickLocalizer, gt_pixel
from pipeline.bench.report import load_runs, save_run, write_report
from pipeline.bench.runner import RunSpec, run_benchmark
from pipeline.task import load_task


@pytest.fixture(scope="module")
def report(tiny_set, tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    for loc in ("gt", "click"):
        rows, meta = run_benchmark(tiny_set, RunSpec(loc), out_dir=out, workers=1, progress=False)
        save_run(out, rows, meta)
    write_report(out)
    return out


def test_click_noise_is_reproducible_and_sized(tiny_set):
    task = load_task(tiny_set / "000-direct_surface")
    a = SimClickLocalizer(task, 3.0, seed=0).localize_sync().pixel
    b = SimClickLocalizer(task, 3.0, seed=0).localize_sync().pixel
    c = SimClickLocalizer(task, 0.0).localize_sync().pixel
    assert a == b and np.allclose(c, gt_pixel(task))


def test_report_files_and_summary_schema(report):
    summary = json.loads((report / "summary.json").read_text())
    assert set(summary) == {"gt", "click"}
    for k in ("n", "mps", "pe_mean_cm", "pe_median_cm", "ps", "latency_ms_p50", "wall_s"):
        assert k in summary["gt"]
    assert summary["gt"]["n"] == 4
    lines = [json.loads(x) for x in (report / "results.jsonl").read_text().splitlines()]
    assert len(lines) == 8
    for r in lines:
        for k in ("task_id", "category", "status", "pe_cm", "pixel", "p_star_world"):
            assert k in r
    gt_rows = [r for r in lines if r["localizer"] == "gt"]
    assert sum(r["status"] == "ok" for r in gt_rows) >= 3
    md = (report / "report.md").read_text()
    assert "| gt |" in md and "| click |" in md and "Stage-wise failure breakdown" in md
    for f in ("pe_cdf.svg", "pe_by_category.svg", "latency_stages.svg", "results.json"):
        assert (report / f).is_file()
    assert (report / "pe_cdf.svg").read_text().startswith("<svg")


def test_runs_combine_into_one_table(report, tmp_path):
    other = tmp_path / "other"
    rows = json.loads((report / "runs" / "gt.json").read_text())["rows"]
    save_run(other, rows, {"name": "gt-copy", "localizer": "gt", "n": len(rows), "wall_s": 1.0})
    combined = tmp_path / "combined"
    runs = load_runs(report, other)
    for doc in runs.values():
        save_run(combined, doc["rows"], doc["meta"])
    summary = write_report(combined)
    assert set(summary) == {"gt", "click", "gt-copy"}


def test_replay_run_over_simulated_edits(tiny_set, tmp_path):
    labels = write_edits(tiny_set, tmp_path / "edits", ["clean", "no_dot"], workers=1)
    assert len(labels) == 8
    rows, meta = run_benchmark(tiny_set, RunSpec("replay", label="sim-clean", config={"folder": str(tmp_path / "edits" / "clean")}),
                               workers=1, progress=False)
    assert meta["name"] == "sim-clean" and len(rows) == 4
    assert sum(r["loc_status"] == "ok" for r in rows) >= 3
    rows2, _ = run_benchmark(tiny_set, RunSpec("replay", config={"folder": str(tmp_path / "edits" / "no_dot")}),
                             workers=1, progress=False)
    assert all(r["status"] == "no_marker" for r in rows2)


def test_editsim_labels_and_evaluation(tiny_set, tmp_path):
    task = load_task(tiny_set / "010-variable_texture") if (tiny_set / "010-variable_texture").exists() else \
        load_task(sorted(tiny_set.glob("*/task.json"))[0].parent)
    img, lab = simulate(task, "resample_gemini")
    assert lab["expected_status"] == "ok" and img.shape[1] != task.scene.width
    img2, lab2 = simulate(task, "two_dots")
    assert lab2["expected_status"] == "ambiguous_marker" and "second_dot" in lab2
    assert np.array_equal(simulate(task, "two_dots")[0], img2)     # deterministic
    arts = ["clean", "jpeg", "no_dot", "two_dots", "hallucinated_object"]
    write_edits(tiny_set, tmp_path / "e", arts, workers=1)
    out = evaluate_editsim(tiny_set, tmp_path / "e", workers=1)
    per = out["per_artifact"]
    assert set(per) == set(arts)
    assert per["clean"]["mps"] >= 75 and per["no_dot"]["correct_pct"] == 100
    assert (tmp_path / "e" / "editsim_report.md").is_file()
    assert set(ARTIFACTS[a][0] for a in ARTIFACTS) == {"visible", "failure", "faint"}


def test_editsim_dot_sits_at_the_tasks_simulated_click(tiny_set):
    """So a detected dot's PE compares per task with the click run (same sigma and seed)."""
    task = load_task(sorted(tiny_set.glob("*/task.json"))[0].parent)
    _, lab = simulate(task, "clean", seed=4)
    click = SimClickLocalizer(task, 3.0, seed=4).localize_sync().pixel
    assert lab["dot_at"] == "click"
    assert np.allclose(lab["dot_pixel"], click, atol=0.01)
    assert not np.allclose(lab["dot_pixel"], gt_pixel(task), atol=0.01)     # the click noise is there
    _, lab_gt = simulate(task, "clean", seed=4, dot_at="gt")
    assert np.allclose(lab_gt["dot_pixel"], gt_pixel(task), atol=0.01)
    with pytest.raises(ValueError, match="dot_at"):
        simulate(task, "clean", dot_at="elsewhere")
