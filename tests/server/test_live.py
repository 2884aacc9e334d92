"""Against real `aermani-place serve` processes on 127.0.0.1: flights with the simulated vehicle
over MAVLink/UDP, SSE streams, abort, restarts after kill -9, Ctrl-C, keys that must not leak,
and the planner's example client."""
from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import threading
import time

import httpx
import pytest

from tests.pipeline.localize.emulators import GeminiEmulator
from tests.vehicle.conftest import SimProcess, free_udp_port
from vehicle.profile import load_profile

from .conftest import ROOT, TOKEN, children_of, gt_pixel, pid_alive, wait_state

SECRET = "sk-live-SECRET-4242-do-not-leak"


class SSE:
    """Reads one SSE stream in a thread; keeps every (event, data, id)."""

    def __init__(self, base: str, path: str, headers: dict | None = None):
        self.events: list[tuple[str, dict, str | None]] = []
        self.raw: list[str] = []
        self.done = threading.Event()
        self._t = threading.Thread(target=self._run, args=(base, path, headers or {}), daemon=True)
        self._t.start()

    def _run(self, base, path, headers):
        ev, data, eid = "message", [], None
        try:
            with httpx.stream("GET", base + path, headers=headers, timeout=httpx.Timeout(120, read=120)) as r:
                for line in r.iter_lines():
                    self.raw.append(line)
                    if line.startswith("event:"):
                        ev = line[6:].strip()
                    elif line.startswith("data:"):
                        data.append(line[5:].strip())
                    elif line.startswith("id:"):
                        eid = line[3:].strip()
                    elif line == "" and data:
                        self.events.append((ev, json.loads("\n".join(data)), eid))
                        ev, data, eid = "message", [], None
        except httpx.HTTPError:
            pass
        finally:
            self.done.set()

    def wait(self, pred, timeout_s: float = 60.0):
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            for e in list(self.events):
                if pred(e):
                    return e
            time.sleep(0.05)
        raise AssertionError(f"no such event in {timeout_s} s; got kinds {[e[0] for e in self.events][-20:]}")


def _states(c, jid):
    return [h["to_state"] for h in c.get(f"/api/v1/jobs/{jid}").json()["history"]]


def test_demo_click_and_replay_jobs_fly_to_done(serve_factory, scenes_dir):
    sp = serve_factory("--demo", "--no-view3d")
    c = sp.client()
    v = c.get("/api/v1/vehicle").json()
    assert v["connected"] and v["simulated"] and v["link_ok"]
    # Click mode: the click (here: the ground-truth pixel) is the localization
    gt = gt_pixel(scenes_dir / "demo-direct-surface")
    j = c.post("/api/v1/jobs", json={"scene_id": "demo-direct-surface", "localizer": {"name": "click"}}).json()
    assert j["state"] == "created"
    late = SSE(sp.base, f"/api/v1/jobs/{j['id']}/events")           # connected before anything happens
    late.wait(lambda e: e[0] == "snapshot")
    j = c.post(f"/api/v1/jobs/{j['id']}/override", json={"pixel": gt}).json()
    assert j["state"] == "awaiting_confirmation", j["message"]
    r1 = c.post(f"/api/v1/jobs/{j['id']}/confirm", json={"plan_revision": j["revision"]})
    r2 = c.post(f"/api/v1/jobs/{j['id']}/confirm", json={"plan_revision": j["revision"]})
    assert r1.status_code == 202 and r2.status_code == 200
    assert r1.json()["execution"]["id"] == r2.json()["execution"]["id"]        # executed once
    assert c.post(f"/api/v1/jobs/{j['id']}/override", json={"pixel": gt}).status_code == 409   # override after confirm
    busy = c.post("/api/v1/jobs", json={"scene_id": "demo-sample", "localizer": {"name": "click", "config": {"pixel": gt_pixel(scenes_dir / "demo-sample")}}}).json()
    busy = wait_state(c, busy["id"], "awaiting_confirmation")
    r = c.post(f"/api/v1/jobs/{busy['id']}/confirm", json={"plan_revision": busy["revision"]})
    assert r.status_code == 409 and r.json()["holder_job_id"] == j["id"]       # one job holds the vehicle
    # a client connecting in the middle gets the current state first
    mid = SSE(sp.base, f"/api/v1/jobs/{j['id']}/events")
    mid.wait(lambda e: e[0] == "snapshot")
    assert mid.events[0][0] == "snapshot" and mid.events[0][1]["state"] == "executing"
    done = wait_state(c, j["id"], {"done", "failed", "aborted"}, timeout_s=120)
    assert done["state"] == "done", done["message"]
    res = done["execution"]["result"]
    # the stream ran throughout and never stalled (a gap past the sim profile's stall_detect_s, 0.9 s,
    # holds the vehicle; 327-534 ms were read with two busy loops on this 2-core host); the rate as
    # measured at the vehicle is at least half its 20 Hz - not more: the console here is its own
    # process and with a busy loop beside two test groups on 2 cores it read 13.5 Hz on a flight that
    # released 4 mm from the plan (how fast it streams is scripts/bench_setpoints.py's to measure)
    assert res["release_error_m"] <= 0.03, res
    stall_ms = load_profile("sim").stream.stall_detect_s * 1000.0      # the demo console's profile
    assert res["setpoint_measured_at"] == "vehicle" and res["setpoint_rate_hz"] >= 10.0 and res["max_gap_ms"] < stall_ms, (
        {k: res[k] for k in ("setpoint_rate_hz", "setpoint_interval_p99_ms", "max_gap_ms", "setpoints_sent")})
    assert done["execution"]["outcome"]["rest_error_m"] < 0.03
    late.done.wait(20)
    kinds = [e[0] for e in late.events]
    assert kinds[0] == "snapshot" and "revision" in kinds and "stage" in kinds
    phases = [e[1]["phase"] for e in late.events if e[0] == "vehicle" and e[1].get("kind") == "phase"]
    assert {"descent", "release", "retract"} <= set(phases)
    assert any(e[0] == "vehicle" and e[1].get("kind") == "position" for e in late.events)
    assert late.events[-1][0] == "state" and late.events[-1][1]["to"] == "done"
    assert c.get(f"/api/v1/jobs/{j['id']}/artefacts/height.svg").text.startswith("<svg")
    # replay mode: the stored edit through the marker detector, then the flight
    rj = c.post("/api/v1/jobs", json={"scene_id": "demo-sample", "localizer": {"name": "replay"}}).json()
    rj = wait_state(c, rj["id"], {"awaiting_confirmation", "failed"})
    assert rj["state"] == "awaiting_confirmation" and rj["localization"]["backend"] == "replay"
    c.post(f"/api/v1/jobs/{rj['id']}/confirm", json={"plan_revision": rj["revision"]})
    rj = wait_state(c, rj["id"], {"done", "failed", "aborted"}, timeout_s=120)
    assert rj["state"] == "done" and rj["execution"]["result"]["release_error_m"] <= 0.03
    sim_pid = children_of(sp.proc.pid)
    assert sim_pid
    # Ctrl-C stops everything it started and closes the database cleanly
    assert sp.stop(signal.SIGINT) is not None
    for pid in sim_pid:
        t_end = time.monotonic() + 5
        while pid_alive(pid) and time.monotonic() < t_end:
            time.sleep(0.1)
        assert not pid_alive(pid), "a child (the simulated vehicle, a CPU worker) outlived the console"
    db = sqlite3.connect(sp.data / "console.db")
    assert db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    assert db.execute("SELECT COUNT(*) FROM jobs WHERE state = 'done'").fetchone()[0] == 2
    wal = sp.data / "console.db-wal"
    assert not wal.exists() or wal.stat().st_size == 0
    assert TOKEN not in sp.output()


def test_abort_during_descent_holds_the_vehicle(serve_factory, tmp_path, scenes_dir):
    port = free_udp_port()
    sim = SimProcess(port, tmp_path / "sim.jsonl", ["--start", "hover"]).start()
    try:
        # a vehicle given by URL flies only with a profile (#20): the simulated vehicle's
        sp = serve_factory("--vehicle", f"udpin://127.0.0.1:{port}", "--vehicle-profile", "sim", "--no-view3d")
        c = sp.client()
        gt = gt_pixel(scenes_dir / "demo-sample")
        j = c.post("/api/v1/jobs", json={"scene_id": "demo-sample", "localizer": {"name": "click", "config": {"pixel": gt}}}).json()
        j = wait_state(c, j["id"], "awaiting_confirmation")
        es = SSE(sp.base, f"/api/v1/jobs/{j['id']}/events")
        c.post(f"/api/v1/jobs/{j['id']}/confirm", json={"plan_revision": j["revision"]})
        es.wait(lambda e: e[0] == "vehicle" and e[1].get("kind") == "phase" and e[1]["phase"] == "descent", 60)
        r = c.post(f"/api/v1/jobs/{j['id']}/abort", json={"reason": "test abort"})
        assert r.status_code == 200 and r.json()["state"] == "executing"
        es.wait(lambda e: e[0] == "abort_requested")
        j = wait_state(c, j["id"], {"aborted", "done", "failed"}, timeout_s=30)
        assert j["state"] == "aborted" and j["execution"]["result"]["status"] == "aborted"
        assert j["execution"]["result"]["release_p_world"] is None            # never opened the gripper
        time.sleep(1.0)
        modes = [e for e in sim.events() if e["event"] == "mode"]
        assert modes[-1]["mode"] in ("HOLD", "POSCTL", "LOITER"), modes[-3:]
        v1 = c.get("/api/v1/vehicle").json()["p_body_world"]
        time.sleep(1.5)
        v2 = c.get("/api/v1/vehicle").json()["p_body_world"]
        assert max(abs(a - b) for a, b in zip(v1, v2)) < 0.05                # holding still
        assert not any(e["event"] == "released" for e in sim.events())
    finally:
        sim.stop()


def test_abort_while_localizing_cancels_the_model_call(serve_factory, scenes_dir):
    with GeminiEmulator(api_key=SECRET, delay_s=30.0) as emu:
        sp = serve_factory("--no-view3d", env={"GEMINI_API_KEY": SECRET, "AERMANI_GEMINI_BASE_URL": emu.url})
        c = sp.client()
        j = c.post("/api/v1/jobs", json={"scene_id": "demo-sample", "localizer": {"name": "gemini"}}).json()
        assert j["state"] == "localizing"
        t_end = time.monotonic() + 10
        while not emu.requests and time.monotonic() < t_end:
            time.sleep(0.05)
        assert emu.requests, "the model was never called"
        t0 = time.monotonic()
        a = c.post(f"/api/v1/jobs/{j['id']}/abort").json()
        waited = time.monotonic() - t0
        assert a["state"] == "aborted" and waited < 10.0       # cancelled, not awaited (the model takes 30 s)
        assert _states(c, j["id"]) == ["created", "localizing", "aborted"]
        time.sleep(0.5)
        assert c.get(f"/api/v1/jobs/{j['id']}").json()["state"] == "aborted"   # the late answer changes nothing


def test_a_key_in_the_environment_appears_nowhere(serve_factory, scenes_dir):
    with GeminiEmulator(api_key=SECRET, scene_size=(640, 480), dot=(200.0, 253.0)) as emu:
        sp = serve_factory("--no-view3d", "--log-level", "debug",
                           env={"GEMINI_API_KEY": SECRET, "AERMANI_GEMINI_BASE_URL": emu.url})
        c = sp.client()
        j = c.post("/api/v1/jobs", json={"scene_id": "demo-sample", "localizer": {"name": "gemini"}}).json()
        es = SSE(sp.base, f"/api/v1/jobs/{j['id']}/events")
        j = wait_state(c, j["id"], {"awaiting_confirmation", "failed"})
        assert j["localization"]["backend"] == "gemini"
        assert emu.requests[0].headers["x-goog-api-key"] == SECRET     # the key did reach the provider...
        bodies = [c.get(p).text for p in ("/api/v1/localizers", "/api/v1/jobs", f"/api/v1/jobs/{j['id']}", "/openapi.json",
                                          "/api/v1/info", "/api/v1/vehicle", f"/api/v1/jobs/{j['id']}/artefacts/trajectory.json")]
        bad = c.post("/api/v1/jobs", json={"scene_id": "demo-sample", "localizer": {"name": "gemini", "config": {"api_key": SECRET}}})
        bodies.append(bad.text)
        c.post(f"/api/v1/jobs/{j['id']}/abort")
        es.done.wait(10)
        sp.stop()
        for text in [*bodies, "\n".join(es.raw), sp.output()]:       # ...and nowhere else
            assert SECRET not in text
        assert TOKEN not in sp.output()


def test_restart_after_kill9_interrupts_and_never_flies_again(serve_factory, tmp_path, scenes_dir):
    port = free_udp_port()
    sim = SimProcess(port, tmp_path / "sim.jsonl", ["--start", "hover"]).start()
    args = ("--vehicle", f"udpin://127.0.0.1:{port}", "--vehicle-profile", "sim", "--no-view3d")
    try:
        with GeminiEmulator(api_key=SECRET, delay_s=60.0) as emu:
            env = {"GEMINI_API_KEY": SECRET, "AERMANI_GEMINI_BASE_URL": emu.url}
            sp = serve_factory(*args, env=env)
            c = sp.client()
            a = c.post("/api/v1/jobs", json={"scene_id": "demo-sample", "localizer": {"name": "gemini"}}).json()
            ok = c.post("/api/v1/jobs", json={"scene_id": "demo-sample", "localizer": {"name": "click",
                                              "config": {"pixel": gt_pixel(scenes_dir / "demo-sample")}}}).json()
            ok = wait_state(c, ok["id"], "awaiting_confirmation")
            kids = children_of(sp.proc.pid)                              # the CPU worker processes
            assert kids
            sp.kill9()                                                   # 1: in the middle of localizing
            t_end = time.monotonic() + 5
            while any(pid_alive(k) for k in kids) and time.monotonic() < t_end:
                time.sleep(0.1)
            assert not [k for k in kids if pid_alive(k)], "a worker process outlived the killed console"
            sp2 = serve_factory(*args, env=env)
            c2 = sp2.client()
            ja = c2.get(f"/api/v1/jobs/{a['id']}").json()
            assert ja["state"] == "interrupted" and "nothing was resumed" in ja["message"]
            assert [h["to_state"] for h in ja["history"]] == ["created", "localizing", "interrupted"]
            assert c2.get(f"/api/v1/jobs/{ok['id']}").json()["state"] == "awaiting_confirmation"   # resting jobs as they were
            c2.post(f"/api/v1/jobs/{ok['id']}/confirm", json={"plan_revision": ok["revision"]})
            es = SSE(sp2.base, f"/api/v1/jobs/{ok['id']}/events")
            es.wait(lambda e: e[0] == "vehicle" and e[1].get("kind") == "phase" and e[1]["phase"] == "descent", 60)
            sp2.kill9()                                                  # 2: during the flight
            t_kill = time.time()
            time.sleep(2.5)                                              # the sim's offboard-loss failsafe
            n_before = len(sim.events())
            sp3 = serve_factory(*args, env=env)
            c3 = sp3.client()
            jf = c3.get(f"/api/v1/jobs/{ok['id']}").json()
            assert jf["state"] == "interrupted" and "not commanded again" in jf["message"]
            assert jf["allowed_actions"] == ["override", "abort"]
            # the same confirm again is the same (interrupted) execution: idempotent, nothing flies;
            # flying again needs a new plan revision (override) and a confirm of it
            again = c3.post(f"/api/v1/jobs/{ok['id']}/confirm", json={"plan_revision": jf["revision"]})
            assert again.status_code == 200 and again.json()["state"] == "interrupted"
            assert again.json()["execution"]["id"] == jf["execution"]["id"]
            assert jf["execution"]["result"]["status"] == "interrupted"
            assert c3.get(f"/api/v1/jobs/{a['id']}").json()["state"] == "interrupted"
            time.sleep(3.0)
            after = sim.events()[n_before:]
            assert not [e for e in after if e["event"] in ("armed", "released") or
                        (e["event"] == "mode" and e.get("mode") == "OFFBOARD")], after
            assert any(e["event"] == "offboard_lost" for e in sim.events())   # PX4-like failsafe took over at the kill
            assert c3.get("/api/v1/vehicle").json()["holder_job_id"] is None
            del t_kill
    finally:
        sim.stop()


def test_planner_client_places_a_demo_scene(serve_factory):
    sp = serve_factory("--demo", "--no-view3d")
    out = subprocess.run([sys.executable, str(ROOT / "scripts" / "planner_client.py"), "--url", sp.base, "--token", TOKEN,
                          "--scene", "demo-sample", "--localizer", "replay", "--yes"],
                         capture_output=True, text=True, timeout=180, cwd=ROOT)
    assert out.returncode == 0, out.stdout + out.stderr
    last = json.loads(out.stdout.strip().splitlines()[-1])
    assert last["state"] == "done" and last["release_error_m"] <= 0.03
    assert "stage plan" in out.stdout and "flight phase: descent" in out.stdout
    job = sp.client().get(f"/api/v1/jobs/{last['job_id']}").json()
    assert job["execution"]["revision"] == job["revision"]


def test_non_loopback_bind_warns(tmp_path, scenes_dir):
    from .conftest import ServeProcess
    sp = ServeProcess(tmp_path, scenes_dir, ["--host", "0.0.0.0", "--no-view3d"], env={"AERMANI_SERVE_TOKEN": ""})
    sp.start()
    try:
        out = sp.output()
        assert "WARNING: binding beyond loopback: reads need a token too" in out and "generated, not configured" in out
        tok = out.split("#token=")[1].split()[0]
        assert len(tok) >= 24
        c = httpx.Client(base_url=sp.base)
        assert c.post("/api/v1/jobs", json={"scene_id": "demo-sample"}).status_code == 401
        assert c.get("/api/v1/jobs").status_code == 401                     # reads need it too here
        assert c.post("/api/v1/jobs", json={"scene_id": "demo-sample"}, headers={"Authorization": f"Bearer {tok}"}).status_code == 202
    finally:
        sp.stop()
    assert os.path.exists(sp.data / "console.db")
