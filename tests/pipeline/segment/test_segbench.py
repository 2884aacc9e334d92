"""`aermani-place bench segment`: IoU on generated object views and the placement check."""
import json
import subprocess
import sys

import numpy as np
import pytest

from pipeline.bench.segbench import bbox_prompt, center_click, evaluate_segmenter


@pytest.fixture(scope="module")
def two_tasks(tmp_path_factory):
    from pipeline.bench.generate import GenConfig, generate_tasks
    out = tmp_path_factory.mktemp("segbench")
    generate_tasks(out, n=2, seed=0, cfg=GenConfig(width=640, height=360, border_px=20), workers=1,
                   categories=["direct_surface", "variable_texture"])
    return out


def test_simulated_prompts():
    m = np.zeros((50, 80), bool)
    m[10:30, 20:70] = True
    m[10:30, 40:45] = False          # a concave (U-shaped) mask: its centroid would lie outside it
    m[25:30, 40:45] = True
    u, v = center_click(m)
    assert m[int(v), int(u)]
    assert bbox_prompt(m, 2) == (18.0, 8.0, 72.0, 32.0)


def test_evaluate_reports_iou_and_placement(two_tasks):
    doc = evaluate_segmenter(two_tasks, "tabletop")
    s = doc["summary"]
    assert doc["n"] == 2 and s["click"]["mean_iou"] >= 0.9 and s["box"]["mean_iou"] >= 0.9
    assert set(s["click"]["by_category"]) == {"direct_surface", "variable_texture"}
    p = s["placement"]
    assert p["both_ok"] == 2 and p["pe_abs_diff_max_cm"] <= 0.2


def test_cli_writes_the_report(two_tasks, tmp_path):
    r = subprocess.run([sys.executable, "-m", "cli", "bench", "segment", str(two_tasks), "--mode", "click",
                        "--no-placement", "--out", str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "mean IoU" in (tmp_path / "segment_report.md").read_text()
    doc = json.loads((tmp_path / "segment_results.json").read_text())
    assert doc["summary"]["click"]["mean_iou"] >= 0.9 and "box" not in doc["summary"]
