"""Multi-step tasks (POST /api/v1/tasks) against real `serve --demo` processes, through
aermani_client: two steps run one after the other to done, each flying only after its own
confirm; a failing second step stops the task, names itself and leaves the first step's record
intact; a step without a scene fails clearly while capture is not here; a restart (kill -9)
resumes nothing."""
from __future__ import annotations

import sqlite3
import time

import pytest

from aermani_client import ApiProblem, Client

from .conftest import TOKEN


def _step_job(c: Client, task_id: str, i: int, timeout_s: float = 60.0) -> str:
    t_end = time.monotonic() + timeout_s
    while (job_id := c.task(task_id).steps[i].job_id) is None:
        assert time.monotonic() < t_end, f"step {i} never started: {c.task(task_id)}"
        time.sleep(0.1)
    return job_id


def _confirm_when_planned(c: Client, job_id: str) -> None:
    job = c.wait_for(job_id, "awaiting_confirmation", 90)
    assert job.state == "awaiting_confirmation", job.message
    c.confirm(job_id, job.revision)            # the test is the operator here


def _task_end(c: Client, task_id: str, timeout_s: float = 120.0):
    t_end = time.monotonic() + timeout_s
    while (t := c.task(task_id)).state == "running":
        assert time.monotonic() < t_end, f"task still running: {t}"
        time.sleep(0.2)
    return t


def test_two_steps_run_in_order_each_after_its_confirm(serve_factory):
    sp = serve_factory("--demo", "--no-view3d")
    with Client(sp.base, token=TOKEN) as c:
        task = c.create_task([{"instruction": "place the battery in the red bin", "object": "battery",
                               "scene_id": "demo-sample", "localizer": {"name": "replay"}},
                              {"instruction": "put the spice jar on the cardboard box", "scene_id": "demo-direct-surface",
                               "localizer": {"name": "replay"}}], name="two placements")
        assert task.state == "running" and [s.state for s in task.steps][1] == "pending"
        first = _step_job(c, task.id, 0)
        job = c.wait_for(first, "awaiting_confirmation", 90)
        time.sleep(1.0)
        t = c.task(task.id)
        assert t.steps[0].job_state == "awaiting_confirmation" and t.steps[1].job_id is None   # waits for its confirm
        assert c.vehicle().holder_job_id is None
        c.confirm(first, job.revision)
        second = _step_job(c, task.id, 1, 120)
        assert c.job(first).state == "done"                  # the next starts only after the flight
        _confirm_when_planned(c, second)
        t = _task_end(c, task.id)
    assert t.state == "done" and t.failed_step is None and "all 2 steps done" in t.message
    assert [s.state for s in t.steps] == ["done", "done"] and [s.job_state for s in t.steps] == ["done", "done"]
    assert t.steps[0].object == "battery"


def test_a_failing_second_step_stops_the_task_and_keeps_the_first(serve_factory):
    sp = serve_factory("--demo", "--no-view3d")
    with Client(sp.base, token=TOKEN) as c:
        task = c.create_task([{"instruction": "place the battery in the red bin", "scene_id": "demo-sample",
                               "localizer": {"name": "replay"}},
                              {"instruction": "place it where the model drew nothing", "scene_id": "demo-no-dot",
                               "localizer": {"name": "replay"}},
                              {"instruction": "never reached", "scene_id": "demo-sample", "localizer": {"name": "replay"}}])
        first = _step_job(c, task.id, 0)
        _confirm_when_planned(c, first)
        t = _task_end(c, task.id)
        assert t.state == "failed" and t.failed_step == 1 and "step 2 of 3 failed" in t.message
        assert [s.state for s in t.steps] == ["done", "failed", "skipped"]
        s0 = t.steps[0]
        assert s0.job_id == first and s0.job_state == "done" and c.job(first).execution.result["status"] == "done"
        assert c.job(t.steps[1].job_id).status == "no_marker"
        # a step without a scene: the demo console captures one with the drone's camera (the whole
        # captured two-step task: test_tasks_capture.py); aborted here while it waits for its click
        t2 = c.create_task([{"instruction": "place the battery in the red bin", "localizer": {"name": "click"}}])
        _step_job(c, t2.id, 0)
        assert c.task(t2.id).steps[0].scene_id.startswith("cap-")
        c.abort_task(t2.id, "test")
        t2 = _task_end(c, t2.id)
        assert t2.state == "aborted" and t2.steps[0].state in ("aborted", "failed")
        with pytest.raises(ApiProblem) as e:                       # a scene that does not exist: refused at once
            c.create_task([{"instruction": "x", "scene_id": "demo-sample"}, {"instruction": "y", "scene_id": "nope"}])
        assert e.value.status == 404 and e.value.field == "steps.1.scene_id"


def test_a_restart_resumes_no_task(serve_factory, tmp_path):
    sp = serve_factory("--demo", "--no-view3d")
    with Client(sp.base, token=TOKEN) as c:
        task = c.create_task([{"instruction": "place the battery in the red bin", "scene_id": "demo-sample",
                               "localizer": {"name": "replay"}},
                              {"instruction": "again", "scene_id": "demo-sample", "localizer": {"name": "replay"}}])
        c.wait_for(_step_job(c, task.id, 0), "awaiting_confirmation", 90)
    sp.kill9()
    sp2 = serve_factory("--demo", "--no-view3d", path=tmp_path)
    with Client(sp2.base, token=TOKEN) as c:
        t = c.task(task.id)
        assert t.state == "interrupted" and "nothing was resumed" in t.message
        assert [s.state for s in t.steps] == ["interrupted", "skipped"]
        time.sleep(1.0)
        assert c.task(task.id).steps[1].job_id is None and c.vehicle().holder_job_id is None
    db = sqlite3.connect(tmp_path / "data" / "console.db")
    assert db.execute("SELECT state FROM tasks WHERE id = ?", (task.id,)).fetchone()[0] == "interrupted"
