"""The console flies stock PX4 SITL (issue 20): `aermani-place serve --vehicle-profile ... --vehicle URL`
as an operator runs it, driven over REST like a task planner - a Click job on the sample task.

One PX4 (instance 9) and one console per test; the tests run one after another."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from server.testing import ConsoleProcess

from .conftest import ROOT

pytestmark = [pytest.mark.px4, pytest.mark.timeout(300)]

INSTANCE = 9
PX4_SITL = ROOT / "vehicle" / "profiles" / "px4-sitl.toml"
# flights about the console's behaviour in the descent, not about precision: gates loose enough for
# a PX4 that was not rebooted for the lab configuration (as tests/px4/test_px4_sitl.py's REACH_DESCENT)
LOOSE = """
[placement]
tolerance_m = 0.5
[placement.settle]
tolerance_m = 0.3
max_speed_m_s = 0.5
wait_s = 10.0
[placement.release]
tolerance_m = 0.15
max_speed_m_s = 0.2
wait_s = 10.0
[limits]
tracking_error_max_m = 0.5
"""


def profile_file(tmp_path: Path, name: str, extra: str) -> Path:
    """px4-sitl.toml with `extra` tables replacing its own (TOML allows a table once)."""
    import tomllib
    base = tomllib.loads(PX4_SITL.read_text())
    base.update({"name": name})
    for k, v in tomllib.loads(extra).items():
        base[k] = {**base.get(k, {}), **v} if isinstance(v, dict) else v

    def emit(d: dict, prefix: str = "") -> list[str]:
        lines = [f"{k} = {json.dumps(v)}" for k, v in d.items() if not isinstance(v, dict)]
        for k, v in d.items():
            if isinstance(v, dict):
                lines += [f"[{prefix}{k}]", *emit(v, f"{prefix}{k}.")]
        return lines

    p = tmp_path / f"{name}.toml"
    p.write_text("\n".join(emit(base)) + "\n")
    return p


@pytest.fixture(scope="module")
def sample_scenes(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("scenes")
    subprocess.run([sys.executable, "-m", "cli", "sample-task", str(root / "sample")], cwd=ROOT, check=True,
                   capture_output=True, timeout=120)
    return root


class Console(ConsoleProcess):
    """`aermani-place serve --vehicle-profile PROFILE --vehicle URL` with the sample task as its one
    scene (copied into its data folder), up; `pixel` is the task's ground truth in its image."""

    def __init__(self, tmp_path: Path, scenes: Path, profile: Path, vehicle_url: str):
        data = tmp_path / "console"
        shutil.copytree(scenes, data / "scenes")
        super().__init__(data, tmp_path / "console.log", ["--no-view3d", "--vehicle-profile", str(profile),
                                                          "--vehicle", vehicle_url, "--log-level", "info"])
        self.start(timeout_s=120)
        from pipeline.geometry import project_world
        from pipeline.task import load_task
        task = load_task(data / "scenes" / "sample")
        uv, _ = project_world(task.p_gt_world, task.scene.intrinsics, task.scene.T_world_cam)
        self.pixel = [float(uv[0][0]), float(uv[0][1])]

    def wait_vehicle(self, want, timeout_s: float, what: str) -> dict:
        t_end = time.monotonic() + timeout_s
        while not want(v := self.vehicle()):
            assert time.monotonic() < t_end, f"vehicle never {what}: {json.dumps(v)[:1500]}\n{self.log()[-2000:]}"
            time.sleep(0.1)
        return v

    def linked(self, timeout_s: float = 90.0) -> dict:
        """Heard (heartbeat, telemetry) - the pose source may still be coming up."""
        return self.wait_vehicle(lambda v: v["connected"] and v["link_ok"], timeout_s, "linked")

    def ready(self, timeout_s: float = 90.0) -> dict:
        """Brought up (the profile's pose source followed by the estimate): a job may fly."""
        return self.wait_vehicle(lambda v: v["ready"] and v["link_ok"], timeout_s, "ready")

    def planned_job(self) -> dict:
        r = self.http.post("/api/v1/jobs", json={"scene_id": "sample",
                                                 "localizer": {"name": "click", "config": {"pixel": self.pixel}}})
        assert r.status_code == 202, r.text
        return self.wait_job(r.json()["id"], {"awaiting_confirmation", "failed"}, 120)

    def confirm(self, job: dict) -> httpx.Response:
        return self.http.post(f"/api/v1/jobs/{job['id']}/confirm", json={"plan_revision": job["revision"]})

    def wait_job(self, job_id: str, states: set[str], timeout_s: float) -> dict:
        t_end = time.monotonic() + timeout_s
        while (job := self.job(job_id))["state"] not in states:
            assert time.monotonic() < t_end, f"job {job_id} still {job['state']}:\n{self.log()[-2000:]}"
            time.sleep(0.5)
        return job

    def wait_phase(self, job_id: str, phase: str, timeout_s: float = 120.0) -> None:
        """Follow the job's event stream until the vehicle reports `phase`."""
        with self.http.stream("GET", f"/api/v1/jobs/{job_id}/events", timeout=httpx.Timeout(timeout_s)) as r:
            ev = None
            for line in r.iter_lines():
                if line.startswith("event:"):
                    ev = line[6:].strip()
                elif line.startswith("data:") and ev == "vehicle":
                    d = json.loads(line[5:])
                    if d.get("kind") == "phase" and d.get("phase") == phase:
                        return
                    if d.get("kind") == "outcome":
                        pytest.fail(f"the flight ended before {phase!r}: {d}")
        pytest.fail(f"the job's stream ended before phase {phase!r}")


@pytest.fixture
def console(tmp_path, sample_scenes):
    made: list[Console] = []

    def start(profile: Path, url: str) -> Console:
        c = Console(tmp_path / f"c{len(made)}", sample_scenes, profile, url)
        made.append(c)
        return c

    yield start
    for c in made:
        c.stop()


def armed_in_log(p) -> bool:
    return "Armed by external command" in p.log()


def in_the_descent(tmp_path, px4, console):
    """A PX4 and a console with the loose gates, a Click job confirmed and followed into its descent."""
    p = px4(INSTANCE)
    c = console(profile_file(tmp_path, "loose", LOOSE), p.url)
    c.ready()
    job = c.planned_job()
    assert job["state"] == "awaiting_confirmation", job.get("message")
    assert c.confirm(job).status_code == 202
    c.wait_phase(job["id"], "descent")
    return p, c, job


def test_plan_outside_the_profiles_fence_refused_before_arming(tmp_path, px4, console):
    """The console's fence is the profile's: the sample plan (release at x 1.55 m) leaves a 1.2 m box."""
    p = px4(INSTANCE)
    prof = profile_file(tmp_path, "small-fence", '[geofence]\nmin_xy_m = [-1.2, -1.2]\nmax_xy_m = [1.2, 1.2]\n')
    c = console(prof, p.url)
    v = c.ready()
    assert v["profile"]["name"] == "small-fence" and v["profile"]["fence"]["max_world_m"][:2] == [1.2, 1.2]
    assert v["profile"]["pose_source"] == "sitl-truth" and v["profile"]["placement_tolerance_m"] == 0.03
    job = c.planned_job()
    assert job["state"] == "awaiting_confirmation", job.get("message")
    r = c.confirm(job)
    assert r.status_code == 409 and r.json()["type"] == "plan_refused", r.text
    assert "geofence" in r.json()["detail"]
    time.sleep(1.0)
    assert not armed_in_log(p) and c.vehicle()["armed"] is False


def test_console_flies_a_click_job_to_done_within_3cm_by_px4s_log(tmp_path, px4, console):
    """The lab's one-time setup from the console (POST /vehicle/setup, PX4 restarted, the console back
    by itself), then a Click job over REST -> confirm -> done; judged by PX4's ULog ground truth at
    PX4's ACCEPTED ack of the gripper command."""
    from scripts.bench_px4 import judge
    p = px4(INSTANCE)
    c = console(PX4_SITL, p.url)
    v = c.ready()
    assert v["profile"]["name"] == "px4-sitl"
    r = c.http.post("/api/v1/vehicle/setup")
    assert r.status_code == 200, r.text
    setup = r.json()
    assert setup["reboot_required"] == ["EKF2_ASP_DELAY", "EKF2_DELAY_MAX"]
    assert setup["message"].startswith("reboot the autopilot: EKF2_ASP_DELAY, EKF2_DELAY_MAX")
    time.sleep(1.0)  # PX4 saves changed parameters shortly after the change
    p.kill()
    p.start(ready="Startup script returned successfully")
    c.linked()       # by itself: nobody called connect
    v = c.ready()
    assert v["reboot_required"] == [] and v["reconnects"] >= 1, v
    v = c.wait_vehicle(lambda v: v["position_quality"]["supports_tolerance"], 30, "supporting 3 cm")
    assert v["position_quality"]["source"].startswith("ODOMETRY")
    job = c.planned_job()
    assert job["state"] == "awaiting_confirmation", job.get("message")
    release_p = job["result"]["release_p_world"]
    r = c.confirm(job)
    assert r.status_code == 202, r.text
    job = c.wait_job(job["id"], {"done", "failed", "aborted"}, 200)
    res = job["execution"]["result"]
    assert job["state"] == "done", res
    p.stop_cleanly()
    truth = judge(sorted(p.workdir.glob("log/*/*.ulg"))[-1], release_p)
    assert truth["judged"], truth
    assert truth["release_error_m"] <= 0.03, truth


def test_abort_from_the_console_in_the_descent_holds(tmp_path, px4, console):
    p, c, job = in_the_descent(tmp_path, px4, console)
    r = c.http.post(f"/api/v1/jobs/{job['id']}/abort", json={"reason": "test: abort in the descent"})
    assert r.status_code in (200, 202), r.text
    job = c.wait_job(job["id"], {"done", "failed", "aborted"}, 60)
    assert job["state"] == "aborted" and job["execution"]["result"]["status"] == "aborted", job["execution"]
    v = c.wait_vehicle(lambda v: v["flight_mode"] in ("HOLD", "POSCTL_HOLD") or "HOLD" in str(v["flight_mode"]), 10, "holding")
    assert v["armed"] is True and p.alive()


def test_px4_killed_mid_flight_link_lost_console_stays_and_reconnects(tmp_path, px4, console):
    p, c, job = in_the_descent(tmp_path, px4, console)
    p.kill()
    job = c.wait_job(job["id"], {"done", "failed", "aborted"}, 30)
    assert job["execution"]["result"]["status"] == "link_lost", job["execution"]
    assert c.alive() and c.http.get("/api/v1/info").status_code == 200
    assert c.vehicle()["holder_job_id"] is None
    p.start(ready="Startup script returned successfully")  # GPS off since the bring-up: no "Ready for takeoff"
    c.linked(120)   # by itself: nobody called connect
    v = c.ready()
    assert v["url"] == p.url and v["holder_job_id"] is None
