"""The CLI contract other tools rely on, run as a real subprocess."""
import json
import subprocess
import sys

import pytest

from pipeline.task import read_color


def run(*args, check_rc=None):
    p = subprocess.run([sys.executable, "-m", "cli", *map(str, args)], capture_output=True, text=True, timeout=120)
    if check_rc is not None:
        assert p.returncode == check_rc, p.stderr + p.stdout
    return p


@pytest.fixture(scope="module")
def task(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli") / "task"
    p = run("sample-task", d, "--edited-example", check_rc=0)
    assert "ground-truth pixel" in p.stdout
    return d


def test_place_with_pixel_prints_one_plan_json(task):
    gt = json.loads((task / "task.json").read_text())["ground_truth"]["p_world"]
    p = run("place", task, "--pixel", "200,253", "--json", check_rc=0)
    doc = json.loads(p.stdout)
    for key in ("status", "pixel", "p_init_world", "p_star_world", "timings_ms", "trajectory"):
        assert key in doc
    assert doc["status"] == "ok" and doc["pixel"] == [200.0, 253.0]
    assert sum((a - b) ** 2 for a, b in zip(doc["p_star_world"], gt)) ** 0.5 < 0.01
    assert {"t_s", "p_world", "phase"} <= set(doc["trajectory"][0])
    assert {pt["phase"] for pt in doc["trajectory"]} == {"transit", "descent", "release", "retract"}
    assert set(doc["timings_ms"]) >= {"localize", "ground", "object", "scene", "refine", "plan"}


def test_place_with_edited_image(task):
    doc = json.loads(run("place", task, "--edited", task / "edited_example.png", "--json", check_rc=0).stdout)
    assert doc["status"] == "ok" and doc["pe_cm"] < 1.0
    # the transit's stretch through space the scene camera did not see (0 on the sample: seen free)
    assert doc["plan"]["unseen_transit_m"] == 0.0


def test_failure_exits_non_zero_with_an_actionable_message(task, tmp_path):
    img = read_color(task / "scene_color.png", "c")
    import cv2
    cv2.imwrite(str(tmp_path / "plain.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    p = run("place", task, "--edited", tmp_path / "plain.png", "--json")
    assert p.returncode == 1
    doc = json.loads(p.stdout)
    assert doc["status"] == "no_marker" and "click the point" in doc["message"]
    p = run("place", tmp_path, "--pixel", "1,1", "--json")
    assert p.returncode == 2 and "task.json" in json.loads(p.stdout)["message"]
    p = run("place", task, "--pixel", "1,2,3")
    assert p.returncode != 0 and "--pixel needs 2" in p.stderr
