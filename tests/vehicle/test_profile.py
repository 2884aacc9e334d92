"""The vehicle profile (vehicle/profile.py): shipped profiles, refusals naming the field, the CLI's
check, override precedence, and the one builder of the executor's configuration."""
from __future__ import annotations

import argparse
import ast
import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vehicle import frames
from vehicle.demo_plan import plan_document, simple_placement_plan
from vehicle.executor import Executor, ExecutorConfig
from vehicle.fence import PolygonGeofence
from vehicle.profile import (PROFILES_DIR, ProfileError, apply_overrides, config_kwargs, default_profile, executor_config,
                             load_profile, shipped_profiles, validate_profile)
from vehicle.safety import Geofence, VehicleError
from vehicle.status import VehicleStatus

from .conftest import ROOT

pytestmark = pytest.mark.timeout(120)

SE3_DOWN = [[0.0, -1.0, 0.0, 0.08], [-1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, -0.05], [0.0, 0.0, 0.0, 1.0]]


def same_config(a: ExecutorConfig, b: ExecutorConfig) -> list[str]:
    """Names of the fields that differ (numpy-aware)."""
    diff = []
    for f in dataclasses.fields(ExecutorConfig):
        x, y = getattr(a, f.name), getattr(b, f.name)
        eq = np.array_equal(x, y) if isinstance(x, np.ndarray) or isinstance(y, np.ndarray) else x == y
        if not eq:
            diff.append(f.name)
    return diff


def execute_parser() -> argparse.ArgumentParser:
    from cli import vehicle
    p = argparse.ArgumentParser()
    vehicle.register(p.add_subparsers(dest="c"))
    return p


def cli_config(*argv: str) -> ExecutorConfig:
    """The ExecutorConfig `execute` would fly with these arguments (its own parser and override code)."""
    from cli.vehicle import profile_overrides
    args = execute_parser().parse_args(["execute", "plan.json", *argv])
    prof = load_profile(args.profile) if args.profile else default_profile()
    return executor_config(prof, profile_overrides(args, prof))


def refused(data: dict) -> ProfileError:
    with pytest.raises(ProfileError) as e:
        validate_profile(data, "bad.toml")
    return e.value


# --- shipped profiles -------------------------------------------------------------------------------

def test_the_three_profiles_ship():
    assert {p.name for p in shipped_profiles()} >= {"sim.toml", "px4-sitl.toml", "lab-mocap.example.toml"}


@pytest.mark.parametrize("path", shipped_profiles(), ids=lambda p: p.name)
def test_every_shipped_profile_loads_and_builds_a_configuration(path):
    prof = load_profile(path)
    assert prof.source == str(path)
    cfg = executor_config(prof)
    assert isinstance(cfg, ExecutorConfig)
    assert cfg.pose_source == prof.pose_source.name


def test_shipped_profiles_load_by_name():
    assert load_profile("sim").name == "sim" and load_profile("px4-sitl").name == "px4-sitl"


def test_sim_profile_is_exactly_todays_defaults_but_its_link_health_times():
    """The simulated vehicle's tests keep their figures: sim.toml, the built-in profile and the
    dataclass defaults are the same configuration, field for field - except that sim.toml allows
    the simulated vehicle (a process on the console's own host) 1.5 s of silence and 0.9 s without
    a new setpoint at the vehicle (the comments there), the latter still under its 1.0 s failsafe."""
    from vehicle.px4 import COM_OF_LOSS_T_S
    sim = load_profile(PROFILES_DIR / "sim.toml")
    assert sim.simulated
    assert sorted(same_config(executor_config(sim), ExecutorConfig())) == ["stale_telemetry_s", "stall_detect_s"]
    assert executor_config(sim).stale_telemetry_s == 1.5 and ExecutorConfig().stale_telemetry_s == 0.8
    assert executor_config(sim).stall_detect_s == 0.9 < COM_OF_LOSS_T_S and ExecutorConfig().stall_detect_s == 0.5
    assert same_config(executor_config(None), ExecutorConfig()) == []


def test_execute_without_profile_or_flags_flies_todays_defaults():
    assert same_config(cli_config(), ExecutorConfig()) == []


def test_px4_sitl_profile_is_what_pose_source_sitl_truth_flies():
    """px4-sitl.toml reproduces `execute --pose-source sitl-truth` (bench_px4.py's 10/10) exactly."""
    prof = load_profile("px4-sitl")
    assert not prof.simulated and prof.pose_source.name == "sitl-truth"
    assert same_config(executor_config(prof), cli_config("--pose-source", "sitl-truth")) == []
    # bench_px4.py's command line on top of either gives the same configuration too
    url = ("--connect", "udpin://127.0.0.1:14548")
    assert same_config(cli_config("--profile", "px4-sitl", *url), cli_config("--pose-source", "sitl-truth", *url)) == []


def test_lab_example_has_a_polygon_fence_and_a_camera():
    prof = load_profile("lab-mocap.example")
    cfg = executor_config(prof)
    assert isinstance(cfg.geofence, PolygonGeofence)
    T = prof.camera.T()
    assert T.shape == (4, 4) and np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3))
    assert cfg.pose_source == "udp-pose" and cfg.pose_source_options == {"port": 14600, "sigma_m": 0.002}


def test_the_builder_sets_every_executor_field():
    """A field added to ExecutorConfig must get its place in the profile (or it would silently fly
    the dataclass default under every profile)."""
    names = {f.name for f in dataclasses.fields(ExecutorConfig)}
    assert set(config_kwargs(default_profile())) == names


# --- refusals name the field ------------------------------------------------------------------------

@pytest.mark.parametrize("data, field", [
    ({"nmae": "x"}, "nmae"),
    ({"limits": {"max_sped_m_s": 1.0}}, "limits.max_sped_m_s"),
    ({"placement": {"release": {"tolerance_cm": 1}}}, "placement.release.tolerance_cm"),
    ({"pose_source": {"name": "sitl-truth", "options": {"sigma": 0.01}}}, "pose_source.options.sigma"),
])
def test_unknown_field_is_refused_naming_it(data, field):
    e = refused(data)
    assert e.fields == [field]
    assert f"{field}: " in e.message and "bad.toml" in e.message


@pytest.mark.parametrize("fence, field", [
    ({"floor_m": 0.5}, "geofence.floor_m"),                                  # home at z 0 below the floor
    ({"ceiling_m": -0.05, "floor_m": -1.0}, "geofence.ceiling_m"),
    ({"min_xy_m": [1.0, -5.0], "max_xy_m": [5.0, 5.0]}, "geofence.min_xy_m"),  # home west of the box
    ({"shape": "polygon", "polygon_xy_m": [[1, 1], [3, 1], [3, 3], [1, 3]]}, "geofence.polygon_xy_m"),
])
def test_fence_that_excludes_home_is_refused(fence, field):
    e = refused({"geofence": fence})
    assert e.fields == [field] and "home" in e.message


def test_home_moved_out_of_the_fence_is_refused_too():
    e = refused({"frame": {"home_world_m": [12.0, 0.0, 0.0]}})
    assert e.fields == ["geofence.min_xy_m"] and "excludes home" in e.message


@pytest.mark.parametrize("data, field", [
    ({"limits": {"max_speed_m_s": -1.0}}, "limits.max_speed_m_s"),
    ({"limits": {"move_accel_m_s2": -0.5}}, "limits.move_accel_m_s2"),
    ({"limits": {"transit_speed_max_m_s": -0.2}}, "limits.transit_speed_max_m_s"),
    ({"placement": {"tolerance_m": -0.03}}, "placement.tolerance_m"),
    ({"placement": {"settle": {"max_speed_m_s": -0.1}}}, "placement.settle.max_speed_m_s"),
    ({"placement": {"release": {"dwell_s": -0.3}}}, "placement.release.dwell_s"),
    ({"stream": {"setpoint_rate_hz": 1.0}}, "stream.setpoint_rate_hz"),
])
def test_negative_limits_are_refused(data, field):
    e = refused(data)
    assert e.fields == [field]
    assert "greater than" in e.message and "(got -" in e.message or "(got 1.0)" in e.message


@pytest.mark.parametrize("T, why", [
    ([[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], "proper rotation"),       # scaled
    ([[-1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], "proper rotation"),      # a reflection
    ([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]], "last row"),
    ([[1, 0, 0], [0, 1, 0], [0, 0, 1]], "4x4"),
])
def test_non_se3_camera_extrinsics_are_refused(T, why):
    e = refused({"camera": {"id": "down", "T_body_cam": T}})
    assert e.fields == ["camera.T_body_cam"] and why in e.message


def test_camera_needs_an_id_and_takes_se3():
    assert refused({"camera": {"T_body_cam": SE3_DOWN}}).fields == ["camera.id"]
    prof = validate_profile({"camera": {"id": "down-rgbd", "T_body_cam": SE3_DOWN}})
    assert prof.camera.id == "down-rgbd" and np.allclose(prof.camera.T(), SE3_DOWN)


def test_other_refusals_name_their_field():
    assert refused({"pose_source": {"name": "gps-magic"}}).fields == ["pose_source.name"]
    assert refused({"abort": {"action": "panic"}}).fields == ["abort.action"]
    assert refused({"connection": {"url": "14540"}}).fields == ["connection.url"]
    assert refused({"geofence": {"shape": "polygon"}}).fields == ["geofence.polygon_xy_m"]
    bowtie = [[-1, -1], [1, 1], [1, -1], [-1, 1]]
    assert "crosses itself" in refused({"geofence": {"shape": "polygon", "polygon_xy_m": bowtie}}).message
    e = refused({"limits": {"max_speed_m_s": -1}, "nmae": 1})
    assert sorted(e.fields) == ["limits.max_speed_m_s", "nmae"]  # every problem at once


def test_a_bad_toml_file_names_the_file(tmp_path):
    p = tmp_path / "broken.toml"
    p.write_text("name = \n")
    with pytest.raises(ProfileError) as e:
        load_profile(p)
    assert "broken.toml" in e.value.message and "TOML" in e.value.message


# --- the CLI ----------------------------------------------------------------------------------------

def run_cli(*argv: str, stdin: str = "") -> subprocess.CompletedProcess:
    code = ("import sys, argparse; from cli import vehicle as v; p = argparse.ArgumentParser(); "
            "v.register(p.add_subparsers(dest='c')); a = p.parse_args(sys.argv[1:]); sys.exit(a.func(a))")
    return subprocess.run([sys.executable, "-c", code, *argv], cwd=ROOT, input=stdin, capture_output=True,
                          text=True, timeout=100)


def test_cli_check_prints_the_resolved_profile():
    r = run_cli("vehicle-profile", "check", str(PROFILES_DIR / "px4-sitl.toml"))
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["name"] == "px4-sitl" and doc["pose_source"]["name"] == "sitl-truth"
    # resolved: the defaults the file leaves out are printed too
    assert doc["placement"]["release"]["dwell_s"] == 0.3 and doc["stream"]["setpoint_rate_hz"] == 20.0
    assert doc["source"].endswith("px4-sitl.toml")


def test_cli_check_names_the_bad_field(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('name = "bad"\nnmae = "typo"\n[limits]\nmax_speed_m_s = -2.0\n')
    r = run_cli("vehicle-profile", "check", str(p))
    assert r.returncode == 2 and r.stdout == ""
    assert "nmae: unknown field" in r.stderr and "limits.max_speed_m_s" in r.stderr
    p.write_text('name = "bad"\n[geofence]\nfloor_m = 0.5\n')
    r = run_cli("vehicle-profile", "check", str(p))
    assert r.returncode == 2 and "geofence.floor_m" in r.stderr and "excludes home" in r.stderr


def test_execute_refuses_a_bad_profile_before_connecting_or_arming(tmp_path, sim_factory):
    sim = sim_factory("--start", "landed")
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\nsimulated = true\n[camera]\nid = "c"\n'
                   'T_body_cam = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 2, 0], [0, 0, 0, 1]]\n')
    plan = tmp_path / "PLAN.json"
    plan.write_text(json.dumps(plan_document((0.4, 0.2, 0.4))))
    r = run_cli("execute", str(plan), "--profile", str(bad), "--connect", f"udpin://127.0.0.1:{sim_factory.port}",
                "--yes", "--json")
    assert r.returncode == 2
    out = json.loads(r.stdout)
    assert out["status"] == "invalid_profile" and "camera.T_body_cam" in out["message"]
    sim.stop()
    assert sim.event("armed") is None and sim.event("stopped")["setpoints"] == 0


def test_execute_refuses_a_flag_that_breaks_the_profile(tmp_path):
    plan = tmp_path / "PLAN.json"
    plan.write_text(json.dumps(plan_document((0.4, 0.2, 0.4))))
    r = run_cli("execute", str(plan), "--profile", "sim", "--max-speed", "-1", "--yes", "--json")
    assert r.returncode == 2 and "limits.max_speed_m_s" in json.loads(r.stdout)["message"]


# --- override precedence ----------------------------------------------------------------------------

def test_flags_override_single_fields_and_the_profile_keeps_the_rest():
    lab = executor_config(load_profile("lab-mocap.example"))
    cfg = cli_config("--profile", "lab-mocap.example", "--max-speed", "1.5", "--release-tolerance", "0.008",
                     "--end-action", "hold", "--connect", "udpin://0.0.0.0:14550")
    assert cfg.max_speed_m_s == 1.5 and cfg.release_tolerance_m == 0.008 and cfg.end_action == "hold"
    assert cfg.connection_url == "udpin://0.0.0.0:14550"
    # everything not given on the command line is the profile's
    assert sorted(same_config(cfg, lab)) == ["connection_url", "end_action", "max_speed_m_s", "release_tolerance_m"]
    assert lab.end_action == "land" and lab.tracking_error_max_m == 0.10


def test_flag_overrides_of_composite_fields():
    cfg = cli_config("--profile", "sim", "--fence", "-3", "-3", "-0.1", "3", "3", "2.5", "--gripper-offset", "0.4",
                     "--home", "0.5", "0", "0")
    assert cfg.geofence == Geofence((-3, -3, -0.1), (3, 3, 2.5))
    assert cfg.p_body_gripper == (0.0, 0.0, -0.4)
    assert np.allclose(cfg.T_world_home, frames.home_pose((0.5, 0, 0)))
    # an override is validated like the file: a fence without home is refused, naming the field
    with pytest.raises(ProfileError) as e:
        cli_config("--profile", "sim", "--fence", "1", "1", "-0.1", "3", "3", "2.5")
    assert e.value.fields == ["geofence.min_xy_m"]


def test_pose_source_flags_over_a_profile():
    # the lab's udp-pose options stay with udp-pose; --pose-port replaces only the port
    cfg = cli_config("--profile", "lab-mocap.example", "--pose-port", "14601")
    assert cfg.pose_source_options == {"port": 14601, "sigma_m": 0.002}
    # another source drops the profile's options (they belong to udp-pose)
    cfg = cli_config("--profile", "lab-mocap.example", "--pose-source", "sitl-truth", "--pose-noise", "0.003")
    assert cfg.pose_source == "sitl-truth" and cfg.pose_source_options == {"sigma_m": 0.003}
    cfg = cli_config("--profile", "px4-sitl", "--no-ekf2-params", "--no-position-check", "--accel-feedforward")
    assert not cfg.set_ekf2_params and not cfg.require_position_quality and cfg.acceleration_feedforward
    assert not cli_config("--profile", "px4-sitl", "--no-accel-feedforward").acceleration_feedforward


def test_apply_overrides_by_dotted_field():
    prof = apply_overrides(load_profile("sim"), {"placement.settle.wait_s": 8.0, "frame.home_yaw_deg": 90.0})
    cfg = executor_config(prof)
    assert cfg.settle_wait_s == 8.0 and np.allclose(cfg.T_world_home, frames.home_pose((0, 0, 0), 90.0))
    assert prof.source == load_profile("sim").source
    with pytest.raises(ProfileError) as e:
        apply_overrides(load_profile("sim"), {"placement.settle.wiat_s": 8.0})
    assert e.value.fields == ["placement.settle.wiat_s"]


# --- the polygon fence ------------------------------------------------------------------------------

L_ROOM = ((-3.0, -2.0), (4.0, -2.0), (4.0, 1.0), (1.0, 1.0), (1.0, 3.0), (-3.0, 3.0))


def test_polygon_fence_points_and_the_corner_between_two_samples():
    f = PolygonGeofence(L_ROOM, -0.1, 2.5)
    pts = np.array([[0, 0, 1], [3.5, 0, 1], [3.5, 2, 1], [0, 0, 2.6], [4, 0, 1], [0, 0, -0.1]], float)
    assert f.outside(pts).tolist() == [False, False, True, True, False, False]
    # from the east wing to the north wing: both inside, the straight line cuts the reflex corner (1, 1)
    path = np.array([[3.0, 0.5, 1.0], [0.5, 2.5, 1.0]])
    assert not f.outside(path[:1]).any() and not f.outside(path[1:]).any()
    assert f.outside(path).tolist() == [False, True]


def test_polygon_fence_refuses_a_plan_before_anything():
    prof = validate_profile({"geofence": {"shape": "polygon", "polygon_xy_m": [list(p) for p in L_ROOM], "ceiling_m": 2.5}})
    ex = Executor(executor_config(prof))
    ex.check_plan(simple_placement_plan((0.5, 0.5, 0.4)))
    with pytest.raises(VehicleError) as e:
        ex.check_plan(simple_placement_plan((3.5, 2.0, 0.4)))  # the missing corner of the L
    assert e.value.vehicle_status == VehicleStatus.GEOFENCE_VIOLATION and "outside the polygon" in e.value.message


# --- one builder --------------------------------------------------------------------------------------

BUILDER = "vehicle/profile.py"
# Known builders outside the profile, each with the reason, until it is routed through the profile.
PENDING: dict[tuple[str, str], str] = {}


def _builders() -> set[tuple[str, str]]:
    """(file, what) for every call that makes an ExecutorConfig - `ExecutorConfig(...)`, or
    `dataclasses.replace(<a config>, ...)` - in the product code and the scripts."""
    found = set()
    for top in ("vehicle", "server", "cli", "scripts"):
        for path in sorted((ROOT / top).rglob("*.py")):
            rel = path.relative_to(ROOT).as_posix()
            if rel == BUILDER:
                continue
            text = path.read_text(encoding="utf-8")
            knows_it = "ExecutorConfig" in text or "executor_config" in text
            for node in ast.walk(ast.parse(text)):
                if not isinstance(node, ast.Call):
                    continue
                fn = node.func
                name = fn.id if isinstance(fn, ast.Name) else fn.attr if isinstance(fn, ast.Attribute) else ""
                if name == "ExecutorConfig":
                    found.add((rel, "ExecutorConfig"))
                elif name == "replace" and node.args and knows_it:
                    arg = ast.unparse(node.args[0])
                    if "cfg" in arg or "config" in arg.lower():
                        found.add((rel, f"replace({arg})"))
    return found


def test_nothing_but_the_profile_builds_an_executor_configuration():
    found = _builders()
    assert found - set(PENDING) == set(), "build ExecutorConfig through vehicle.profile.executor_config"
    # a pending one that is gone must leave the list too
    assert set(PENDING) - found == set()


def test_execute_with_the_sim_profile_flies(tmp_path, sim_factory):
    """The profile path end to end: `execute --profile sim` (its URL overridden by --connect) flies the
    simulated vehicle to `done`."""
    sim = sim_factory("--start", "hover")
    plan = tmp_path / "PLAN.json"
    plan.write_text(json.dumps(plan_document((0.4, 0.2, 0.4))))
    r = run_cli("execute", str(plan), "--profile", "sim", "--connect", f"udpin://127.0.0.1:{sim_factory.port}",
                "--yes", "--json")
    assert r.returncode == 0, r.stdout + r.stderr[-2000:]
    out = json.loads(r.stdout)
    assert out["status"] == "done" and out["release_error_m"] <= 0.03
    assert "profile sim" in r.stderr
    assert sim.event("released") is not None
