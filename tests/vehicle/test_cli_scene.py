"""The CLI (`execute`, `sim-vehicle`) and the simulated outcome on a scene, end to end over UDP."""
from __future__ import annotations

import argparse
import json
import subprocess
import sys

import numpy as np
import pytest

from pipeline.geometry import CameraIntrinsics, RGBDFrame, look_at
from pipeline.task import PlacementTask, save_task
from vehicle.demo_plan import plan_document

from .conftest import ROOT

pytestmark = pytest.mark.timeout(120)


def run_cli(*argv: str, stdin: str = "") -> subprocess.CompletedProcess:
    # through cli.vehicle's own parser so these tests do not depend on the other command groups
    code = ("import sys, argparse; from cli import vehicle as v; p = argparse.ArgumentParser(); "
            "v.register(p.add_subparsers(dest='c')); a = p.parse_args(sys.argv[1:]); sys.exit(a.func(a))")
    return subprocess.run([sys.executable, "-c", code, *argv], cwd=ROOT, input=stdin, capture_output=True,
                          text=True, timeout=100)


def write_plan(tmp_path, doc) -> str:
    path = tmp_path / "PLAN.json"
    path.write_text(json.dumps(doc))
    return str(path)


def test_registers_subcommands():
    from cli import vehicle
    p = argparse.ArgumentParser()
    vehicle.register(p.add_subparsers(dest="c"))
    a = p.parse_args(["execute", "x.json", "--connect", "udpin://127.0.0.1:1", "--yes", "--json"])
    assert a.yes and a.json and a.connect == "udpin://127.0.0.1:1"
    assert p.parse_args(["sim-vehicle", "--port", "14541"]).port == 14541


def test_refuses_plan_that_is_not_ok(tmp_path):
    path = write_plan(tmp_path, {"status": "no_collision_free_point", "message": "nothing nearby"})
    r = run_cli("execute", path, "--connect", "udpin://127.0.0.1:9", "--yes", "--json")
    assert r.returncode == 2
    out = json.loads(r.stdout)
    assert out["status"] == "invalid_plan" and "no_collision_free_point" in out["message"]
    r = run_cli("execute", write_plan(tmp_path, {"status": "ok"}), "--yes", "--json")
    assert r.returncode == 2 and "trajectory" in json.loads(r.stdout)["message"]


def test_asks_for_confirmation_and_flies_nothing_without_it(tmp_path, sim_factory):
    sim = sim_factory("--start", "landed")
    path = write_plan(tmp_path, plan_document((0.4, 0.2, 0.4)))
    r = run_cli("execute", path, "--connect", f"udpin://127.0.0.1:{sim_factory.port}", "--json", stdin="no\n")
    assert r.returncode == 1 and json.loads(r.stdout)["status"] == "not_confirmed"
    assert "Type 'yes'" in r.stderr
    sim.stop()
    assert sim.event("armed") is None and sim.event("stopped")["setpoints"] == 0


def test_geofence_refusal_exit_code(tmp_path):
    path = write_plan(tmp_path, plan_document((3.0, 0.0, 0.4)))
    r = run_cli("execute", path, "--yes", "--json", "--fence", "-1", "-1", "-0.1", "1", "1", "3")
    assert r.returncode == 1 and json.loads(r.stdout)["status"] == "geofence_violation"


def _box_scene(tmp_path):
    """A floor at z=0 with a 0.3 m high box top around (0.5, 0.5), seen from 2 m above."""
    K = CameraIntrinsics(200.0, 200.0, 80.0, 60.0, 160, 120)
    depth = np.full((120, 160), 2.0, np.float32)
    depth[40:80, 60:100] = 1.7
    frame = RGBDFrame(np.full((120, 160, 3), 128, np.uint8), depth, K,
                      look_at([0.5, 0.5, 2.0], [0.5, 0.5, 0.0], up=(0, 1, 0)), name="scene")
    return save_task(PlacementTask("place it on the box", frame), tmp_path / "task")


def test_execute_cli_full_placement_on_scene(tmp_path, sim_factory):
    task_dir = _box_scene(tmp_path)
    sim = sim_factory("--start", "hover", "--scene", str(task_dir))
    p_star = (0.5, 0.5, 0.3)
    doc = plan_document(p_star)
    r = run_cli("execute", write_plan(tmp_path, doc), "--connect", f"udpin://127.0.0.1:{sim_factory.port}",
                "--yes", "--json")
    assert r.returncode == 0, r.stdout + r.stderr[-2000:]
    out = json.loads(r.stdout)
    for key in ("status", "release_p_world", "release_error_m", "setpoint_rate_hz", "setpoint_interval_p99_ms",
                "max_gap_ms", "duration_s"):
        assert key in out
    assert out["status"] == "done" and out["release_error_m"] <= 0.03
    assert out["setpoints_sent"] > 100
    rel = sim.event("released")
    # dropped from ~5 cm above the box top, it rests on the box: a real placement error vs P*
    assert rel["rest_p_world"][2] == pytest.approx(0.3, abs=0.01)
    assert np.linalg.norm(np.subtract(rel["rest_p_world"], p_star)) < 0.03
