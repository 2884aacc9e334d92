"""The console and the vehicle profile (issue 20), against the project's simulated vehicle: what
GET /vehicle shows, a real vehicle without a profile plans but does not fly, the profile's fence,
the setup endpoint, a bad profile refused at start, and the link taken up again by itself."""
from __future__ import annotations

import subprocess
import sys
import time

import pytest

from tests.vehicle.conftest import SimProcess, free_udp_port

from .conftest import ROOT, free_port, gt_pixel, wait_state

pytestmark = pytest.mark.timeout(180)


@pytest.fixture
def sim(tmp_path):
    made: list[SimProcess] = []
    port = free_udp_port()

    def start(*args: str) -> SimProcess:
        s = SimProcess(port, tmp_path / f"sim{len(made)}.jsonl", ["--start", "hover", *args])
        made.append(s)
        return s.start()

    start.port = port
    start.url = f"udpin://127.0.0.1:{port}"
    yield start
    for s in made:
        s.stop()


def wait_vehicle(c, want, timeout_s: float = 30.0) -> dict:
    t_end = time.monotonic() + timeout_s
    while not want(v := c.get("/api/v1/vehicle").json()):
        assert time.monotonic() < t_end, v
        time.sleep(0.1)
    return v


def planned(c, scenes_dir) -> dict:
    r = c.post("/api/v1/jobs", json={"scene_id": "demo-sample",
                                     "localizer": {"name": "click", "config": {"pixel": gt_pixel(scenes_dir / "demo-sample")}}})
    assert r.status_code == 202, r.text
    return wait_state(c, r.json()["id"], {"awaiting_confirmation", "failed"}, 60)


def test_status_shows_the_profile_and_the_position_quality(client_factory):
    c = client_factory(demo=True)
    v = wait_vehicle(c, lambda v: v["ready"] and v["position_quality"]["source"] is not None)
    assert v["profile"]["name"] == "sim" and v["profile"]["source"].endswith("sim.toml")
    assert v["profile"]["fence"] == {"shape": "box", "min_world_m": [-10.0, -10.0, -0.1], "max_world_m": [10.0, 10.0, 6.0]}
    assert v["profile"]["pose_source"] == "vehicle" and v["profile"]["placement_tolerance_m"] == 0.03
    q = v["position_quality"]
    assert q["supports_tolerance"] is True and q["fix"] is None and len(q["covariance_diag_m2"]) == 3
    assert v["can_fly"] and v["fly_refusal"] is None and v["reboot_required"] == []


def test_a_real_vehicle_without_a_profile_plans_but_does_not_fly(client_factory, sim, scenes_dir):
    s = sim()
    c = client_factory()
    assert c.post("/api/v1/vehicle/connect", json={"url": sim.url}).status_code == 200
    v = c.get("/api/v1/vehicle").json()
    assert v["profile"] is None and not v["can_fly"] and "--vehicle-profile" in v["fly_refusal"]
    job = planned(c, scenes_dir)
    assert job["state"] == "awaiting_confirmation", job.get("message")   # it plans
    r = c.post(f"/api/v1/jobs/{job['id']}/confirm", json={"plan_revision": job["revision"]})
    assert r.status_code == 409 and r.json()["type"] == "no_vehicle_profile", r.text
    assert "--vehicle-profile" in r.json()["detail"] and "px4-sitl.toml" in r.json()["detail"]
    assert c.get(f"/api/v1/jobs/{job['id']}").json()["state"] == "awaiting_confirmation"
    s.stop()
    assert s.event("armed") is None and s.event("stopped")["setpoints"] == 0


def test_the_profiles_fence_refuses_the_plan_before_arming(client_factory, sim, scenes_dir, tmp_path):
    s = sim()
    prof = tmp_path / "small.toml"
    prof.write_text('name = "small"\n[geofence]\nmin_xy_m = [-1.0, -1.0]\nmax_xy_m = [1.0, 1.0]\n')
    c = client_factory(vehicle_profile=prof, vehicle_url=sim.url)
    wait_vehicle(c, lambda v: v["ready"])
    job = planned(c, scenes_dir)
    r = c.post(f"/api/v1/jobs/{job['id']}/confirm", json={"plan_revision": job["revision"]})
    assert r.status_code == 409 and r.json()["type"] == "plan_refused" and "geofence" in r.json()["detail"], r.text
    s.stop()
    assert s.event("armed") is None and s.event("stopped")["setpoints"] == 0


def test_setup_applies_the_profile_and_lists_what_needs_a_reboot(client_factory, sim):
    sim()
    c = client_factory(vehicle_profile=ROOT / "vehicle" / "profiles" / "sim.toml", vehicle_url=sim.url)
    wait_vehicle(c, lambda v: v["ready"])
    r = c.post("/api/v1/vehicle/setup")
    assert r.status_code == 200, r.text
    d = r.json()
    # the simulated vehicle's own estimate: nothing to set, nothing to reboot
    assert d["profile"] == "sim" and d["pose_source"] == "vehicle" and d["params_set"] == [] and d["reboot_required"] == []
    assert "nothing needs a reboot" in d["message"]
    assert c.get("/api/v1/vehicle").json()["ready"]


def test_the_console_takes_the_link_up_again_by_itself(client_factory, sim):
    """The vehicle goes away and comes back on the same port: nobody calls connect."""
    s = sim()
    c = client_factory(vehicle_profile=ROOT / "vehicle" / "profiles" / "sim.toml", vehicle_url=sim.url)
    wait_vehicle(c, lambda v: v["ready"] and v["link_ok"])
    s.kill()
    # the console drops a link silent for 2 s (a restarted autopilot gets a fresh bring-up)
    v = wait_vehicle(c, lambda v: not v["ready"] and not v["connected"])
    assert v["last_error"] and "reconnecting" in v["last_error"]
    sim()
    v = wait_vehicle(c, lambda v: v["ready"] and v["link_ok"], 60)
    assert v["reconnects"] >= 1 and v["url"] == sim.url


def test_a_bad_profile_stops_serve_at_start_naming_the_field(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\n[limits]\nmax_speed_m_s = -1.0\n')
    r = subprocess.run([sys.executable, "-m", "cli", "serve", "--vehicle-profile", str(bad), "--port", str(free_port()),
                        "--data", str(tmp_path / "data"), "--no-view3d", "--vehicle", "udpin://127.0.0.1:9"],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "limits.max_speed_m_s" in r.stderr and "AERMANI-PLACE console" not in r.stdout
