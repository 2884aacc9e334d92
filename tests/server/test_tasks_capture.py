"""A two-step task on the demo world (#24 with #22): each step captures its scene from the drone's
camera, is placed (the operator clicks: a Click-mode step waits for it), waits for its own confirm,
flies, and is checked by looking before the next starts - both verifications seen. The second
capture shows the first object, and the second step keeps clear of it."""
from __future__ import annotations

import time

import numpy as np

from pipeline.geometry import CameraIntrinsics, project_world

from .conftest import wait_state

BIN_FLOOR_WORLD = np.array([1.55, 0.28, 0.762])   # the demo world's red bin (pipeline/bench/sample.py)


def _step(c, task_id: str, i: int, timeout_s: float = 90.0) -> dict:
    t_end = time.monotonic() + timeout_s
    while (st := c.get(f"/api/v1/tasks/{task_id}").json()["steps"][i])["job_id"] is None:
        assert st["state"] in ("pending", "running"), st
        assert time.monotonic() < t_end, st
        time.sleep(0.2)
    return st


def _click_and_fly(c, st: dict, p_world) -> dict:
    """The operator: click the point on the step's captured scene, hold Confirm (here: the API)."""
    scene = c.get(f"/api/v1/scenes/{st['scene_id']}").json()
    assert scene["source"] == "capture"
    uv, _ = project_world(np.asarray(p_world, float)[None], CameraIntrinsics.from_dict(scene["intrinsics"]),
                          np.asarray(scene["T_world_cam"]))
    job = wait_state(c, st["job_id"], "created")
    r = c.post(f"/api/v1/jobs/{job['id']}/override", json={"pixel": [float(uv[0, 0]), float(uv[0, 1])]})
    assert r.status_code == 200, r.text
    job = wait_state(c, job["id"], ("awaiting_confirmation", "failed"))
    assert job["state"] == "awaiting_confirmation", job["message"]
    time.sleep(0.5)
    r = c.post(f"/api/v1/jobs/{job['id']}/confirm", json={"plan_revision": job["revision"]})
    assert r.status_code == 202, r.text
    return wait_state(c, job["id"], ("done", "failed", "aborted"), timeout_s=120)


def test_two_captured_steps_both_done_and_both_seen(demo):
    c = demo
    r = c.post("/api/v1/tasks", json={"name": "two into the bin", "steps": [
        {"instruction": "place the battery in the red bin", "localizer": {"name": "click"}},
        {"instruction": "place the next one beside it", "localizer": {"name": "click"}}]})
    assert r.status_code in (201, 202), r.text
    task_id = r.json()["id"]
    st0 = _step(c, task_id, 0)
    assert c.get(f"/api/v1/tasks/{task_id}").json()["steps"][1]["job_id"] is None      # one at a time
    job1 = _click_and_fly(c, st0, BIN_FLOOR_WORLD)
    assert job1["state"] == "done", job1["message"]
    v1 = job1["execution"]["verification"]
    assert v1["checked"] and v1["seen"] and v1["error_m"] <= 0.02, v1
    p1 = np.asarray(v1["p_seen_world"])
    st1 = _step(c, task_id, 1, 120)
    assert st1["scene_id"] != st0["scene_id"]                      # a new capture, after the first flight
    job2 = _click_and_fly(c, st1, p1 + [0.0, -0.065, 0.0])          # beside the first: it must be moved clear
    assert job2["state"] == "done", job2["message"]
    p2 = np.asarray(job2["p_star_world"])
    assert np.linalg.norm(p2[:2] - p1[:2]) >= 0.045 and abs(p2[2] - p1[2]) < 0.015   # beside it, not on it
    v2 = job2["execution"]["verification"]
    assert v2["checked"] and v2["seen"] and v2["error_m"] <= 0.02, v2
    t_end = time.monotonic() + 30
    while (t := c.get(f"/api/v1/tasks/{task_id}").json())["state"] == "running":
        assert time.monotonic() < t_end
        time.sleep(0.2)
    assert t["state"] == "done" and [s["state"] for s in t["steps"]] == ["done", "done"], t
    assert all(s["verification"]["seen"] for s in t["steps"])
