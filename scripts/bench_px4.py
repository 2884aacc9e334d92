"""Placements on stock PX4 SITL (SIH quadrotor) with the ground-truth motion-capture pose source,
judged by PX4's own flight log.

Each run: a fresh PX4 instance (../shared/tools/px4-sitl/start), then exactly the command an operator
types -
    aermani-place execute PLAN.json --profile vehicle/profiles/px4-sitl.toml --connect udpin://127.0.0.1:PORT --yes --json
  (the profile builds the configuration `--pose-source sitl-truth` did: tests/vehicle/test_profile.py)
- or, with --via console, the same flight through the console: one `aermani-place serve --vehicle-profile
  px4-sitl.toml --vehicle udpin://127.0.0.1:PORT` for all runs (it reconnects to each fresh PX4 by itself),
  POST /vehicle/setup, PX4 restarted, a Click job on the sample task over REST, confirmed -
- then PX4 is stopped and its ULog read: the release instant is PX4's own `vehicle_command_ack` of
DO_GRIPPER with result ACCEPTED, and the gripper point there comes from
`vehicle_global_position_groundtruth` + `vehicle_attitude_groundtruth` (the body's 0.35 m gripper
offset rotated by the true attitude), in the same frame the pose source uses (NED about SIH_LOC_*).
Nothing of the executor's own estimate enters the release error.

    python scripts/bench_px4.py --runs 10                       # the sample task's plan
    python scripts/bench_px4.py --via console --runs 10         # the same through the console's REST API
    python scripts/bench_px4.py --runs 3 -- --placement-tolerance 0.3 --release-tolerance 0.15
    python scripts/bench_px4.py --runs 2 --plan YAWED_PLAN.json  # a plan that turns (issue #23): also judged by yaw
Prints one line per run and a summary; writes build/bench_px4/summary.json. A plan with a yaw
(release_yaw_deg) is also judged by the true heading at the release (vehicle_attitude_groundtruth).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from server.testing import ConsoleProcess  # noqa: E402 - after the path above
PX4_DIR = Path(os.environ.get("AERMANI_PX4_SITL", ROOT.parent / "shared" / "tools" / "px4-sitl"))
CLI = [sys.executable, "-m", "cli"]
PROFILE = ROOT / "vehicle" / "profiles" / "px4-sitl.toml"


def sample_plan(out: Path) -> Path:
    task, plan = out / "sample", out / "plan.json"
    if not plan.exists():
        subprocess.run([*CLI, "sample-task", str(task), "--edited-example"], cwd=ROOT, check=True, capture_output=True)
        doc = subprocess.run([*CLI, "place", str(task), "--edited", str(task / "edited_example.png"), "--json"],
                             cwd=ROOT, check=True, capture_output=True, text=True).stdout
        plan.write_text(doc)
    return plan


def start_px4(instance: int, wd: Path, ready: str = "Ready for takeoff") -> int:
    out = subprocess.run([str(PX4_DIR / "start"), "-i", str(instance), str(wd)], capture_output=True, text=True,
                         check=True).stdout.split()
    pid = int(out[0])
    t_end = time.monotonic() + 40
    while ready not in (wd / "px4.log").read_text(errors="replace") if (wd / "px4.log").exists() else True:
        if time.monotonic() > t_end:
            raise RuntimeError(f"PX4 not ready in 40 s; see {wd / 'px4.log'}")
        time.sleep(0.2)
    return pid


def stop_px4(pid: int) -> None:
    for sig, wait_s in ((signal.SIGINT, 4.0), (signal.SIGKILL, 3.0)):  # SIGINT: PX4 shuts down, the log closes
        try:
            os.killpg(pid, sig)
        except ProcessLookupError:
            return
        t_end = time.monotonic() + wait_s
        while time.monotonic() < t_end:
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                return
            time.sleep(0.1)


def true_yaw_world_deg(q) -> float:
    """World ENU yaw (deg) of a body whose FRD -> NED attitude is the quaternion q = (w, x, y, z)."""
    w, x, y, z = q
    yaw_ned = math.degrees(math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))
    return (90.0 - yaw_ned + 180.0) % 360.0 - 180.0


def judge(ulog_path: Path, release_p_world, p_body_gripper_m: float = 0.35, release_yaw_deg: float | None = None) -> dict:
    """Release error by PX4's ground truth at PX4's own ACCEPTED ack of DO_GRIPPER (and the heading's,
    when the plan has a release yaw)."""
    from pyulog import ULog

    from vehicle.pose.base import geodetic_to_ned
    u = ULog(str(ulog_path), ["vehicle_command", "vehicle_command_ack", "vehicle_global_position_groundtruth",
                              "vehicle_attitude_groundtruth", "vehicle_local_position_groundtruth",
                              "vehicle_local_position_setpoint"])
    d = {x.name: x.data for x in u.data_list}
    ack = d.get("vehicle_command_ack")
    if ack is None:
        return {"judged": False, "why": "no vehicle_command_ack in the log"}
    # answers to the ground station (MAVSDK's id) after its release command: PX4's payload_deliverer
    # sends itself a "grab" at boot whose uninitialised source id can read 245 too (seen: its ACCEPTED
    # at t = 1.2 s was once taken for the release, 196 cm from the plan)
    cmd = d.get("vehicle_command")
    t_rel0 = 0.0
    if cmd is not None:
        rel = np.flatnonzero((cmd["command"] == 211) & (cmd["source_system"] == 245) & (cmd["param2"] == 0))
        if not rel.size:
            return {"judged": False, "why": "no release command (DO_GRIPPER, action release) in the log"}
        t_rel0 = float(cmd["timestamp"][rel[0]])
    ours = (ack["command"] == 211) & (ack["target_system"] == 245) & (ack["timestamp"] >= t_rel0)
    ok = np.flatnonzero(ours & (ack["result"] == 0))
    prog = np.flatnonzero(ours & (ack["result"] == 5))
    if not ok.size:
        return {"judged": False, "why": "PX4 never accepted a gripper command", "gripper_in_progress_acks": int(prog.size)}
    t = float(ack["timestamp"][ok[0]])
    g = d["vehicle_global_position_groundtruth"]
    lat, lon, alt = (float(np.interp(t, g["timestamp"], g[k])) for k in ("lat", "lon", "alt"))
    p = u.initial_parameters
    n, e, dn = geodetic_to_ned(lat, lon, alt, p["SIH_LOC_LAT0"], p["SIH_LOC_LON0"], p["SIH_LOC_H0"])
    a = d["vehicle_attitude_groundtruth"]
    q = np.array([np.interp(t, a["timestamp"], a[f"q[{i}]"]) for i in range(4)])
    q /= np.linalg.norm(q)
    w, x, y, z = q
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                  [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                  [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    grip_ned = np.array([n, e, dn]) + R @ np.array([0.0, 0.0, p_body_gripper_m])
    grip_world = np.array([grip_ned[1], grip_ned[0], -grip_ned[2]])
    err = grip_world - np.asarray(release_p_world, float)
    # hover quality: the true body vs the setpoint PX4 tracked, in the 3 s before the release
    lp, sp = d["vehicle_local_position_groundtruth"], d.get("vehicle_local_position_setpoint")
    wander = None
    if sp is not None:
        m = (sp["timestamp"] > t - 3e6) & (sp["timestamp"] < t) & np.isfinite(sp["x"])
        if m.any():
            tt = sp["timestamp"][m]
            dxy = np.hypot(np.interp(tt, lp["timestamp"], lp["x"]) - sp["x"][m], np.interp(tt, lp["timestamp"], lp["y"]) - sp["y"][m])
            wander = round(float(np.max(dxy)), 4)
    out = {"judged": True, "release_error_m": round(float(np.linalg.norm(err)), 4),
           "release_error_xyz_m": [round(float(v), 4) for v in err], "gripper_in_progress_acks": int(prog.size),
           "truth_vs_setpoint_xy_max_3s_before_m": wander}
    if release_yaw_deg is not None:
        yaw = true_yaw_world_deg(q)
        out.update(release_yaw_deg=round(yaw, 3),
                   release_yaw_error_deg=round(abs((yaw - float(release_yaw_deg) + 180.0) % 360.0 - 180.0), 3))
    return out


def fly_cli(args, plan: Path, wd: Path, pid: int, port: int) -> tuple[dict, dict | None, object, int, list]:
    """One run through `aermani-place execute`: (result JSON, setup, rc, PX4 pid, release point planned)."""
    cmd = ["aermani-place", "execute", str(plan), "--profile", str(PROFILE), "--connect", f"udpin://127.0.0.1:{port}",
           "--yes", "--json", *args.extra]
    # `python -m cli` from this checkout is `aermani-place` (the console script in a venv may import
    # another checkout's copy)
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    setup = None
    if not args.no_setup:
        # the lab's one-time vehicle setup: the pose source's parameters, then a reboot for those PX4
        # reads at boot only (PX4 SITL: a restart in the same working directory keeps its parameters)
        s = subprocess.run([*CLI, *cmd[1:], "--setup-only"], capture_output=True, text=True, timeout=60, cwd=ROOT, env=env)
        try:
            setup = json.loads(s.stdout.strip().splitlines()[-1])
        except (ValueError, IndexError):
            setup = {"status": "no_json", "stderr": s.stderr[-500:]}
        if setup.get("reboot_required"):
            time.sleep(1.0)
            stop_px4(pid)
            # with GPS off it has no position until the pose source feeds it: no "Ready for takeoff"
            pid = start_px4(args.instance, wd, ready="Startup script returned successfully")
            time.sleep(2.0)
    try:
        r = subprocess.run([*CLI, *cmd[1:]], capture_output=True, text=True, timeout=args.timeout, cwd=ROOT, env=env)
        rc, stdout, stderr = r.returncode, r.stdout, r.stderr
    except subprocess.TimeoutExpired as e:
        rc, stdout, stderr = "timeout", e.stdout or "", e.stderr or ""
    (wd / "execute.stderr").write_text(stderr if isinstance(stderr, str) else stderr.decode(errors="replace"))
    try:
        res = json.loads(stdout.strip().splitlines()[-1])
    except (ValueError, IndexError):
        res = {"status": "no_json"}
    return res, setup, rc, pid, json.loads(plan.read_text())["release_p_world"]


class Console(ConsoleProcess):
    """One `aermani-place serve --vehicle-profile px4-sitl.toml --vehicle URL` for all runs (REST on a
    free port, no 3D view); the sample task is its one scene, flown as a Click job at its ground truth."""

    def __init__(self, out: Path, vehicle_url: str, profile: Path, task_dir: Path):
        self.scenes, self.task_dir = out / "console-scenes", task_dir
        super().__init__(out / "console", out / "console.log",
                         ["--scenes", str(self.scenes), "--no-view3d", "--vehicle-profile", str(profile),
                          "--vehicle", vehicle_url, "--log-level", "info"])

    def start(self) -> "Console":
        import shutil

        from pipeline.geometry import project_world
        from pipeline.task import load_task
        if not (self.scenes / "sample").exists():
            shutil.copytree(self.task_dir, self.scenes / "sample")
        task = load_task(self.scenes / "sample")
        uv, _ = project_world(task.p_gt_world, task.scene.intrinsics, task.scene.T_world_cam)
        self.pixel = [round(float(uv[0][0]), 1), round(float(uv[0][1]), 1)]
        super().start(timeout_s=90)
        return self

    def wait_vehicle(self, want, timeout_s: float) -> dict:
        t_end = time.monotonic() + timeout_s
        while True:
            v = self.vehicle()
            if want(v):
                return v
            if time.monotonic() > t_end:
                raise TimeoutError(f"the console's vehicle is not ready after {timeout_s:.0f} s: {json.dumps(v)[:600]}")
            time.sleep(0.1)

    def wait_job(self, job_id: str, states: set[str], timeout_s: float, poll_s: float = 0.2) -> dict:
        t_end = time.monotonic() + timeout_s
        while (job := self.job(job_id))["state"] not in states:
            if time.monotonic() > t_end:
                raise TimeoutError(f"job {job_id} is {job['state']} after {timeout_s:.0f} s")
            time.sleep(poll_s)
        return job

    def fly(self, args, wd: Path, pid: int, start, stop):
        """One run: the console finds the fresh PX4, sets it up (POST /vehicle/setup), PX4 restarts and the
        console reconnects by itself; then a Click job over REST, confirmed. Returns what fly_cli does + extra."""
        extra: dict = {}
        linked = lambda v: v.get("connected") and v.get("link_ok")  # noqa: E731
        t0 = time.monotonic()
        self.wait_vehicle(linked, 90)
        extra["connect_s"] = round(time.monotonic() - t0, 2)
        setup = None
        if not args.no_setup:
            r = self.http.post("/api/v1/vehicle/setup")
            setup = {"http": r.status_code, **r.json()}
            if setup.get("reboot_required"):
                time.sleep(1.0)
                stop(pid)
                t_start = time.monotonic()
                pid = start("Startup script returned successfully")
                t_up = time.monotonic()
                v = self.wait_vehicle(linked, 60)
                t_link = time.monotonic()
                # PX4's heartbeat starts between its process start and the end of its startup script
                extra["reconnect_s"] = round(t_link - t_up, 2)
                extra["reconnect_from_px4_start_s"] = round(t_link - t_start, 2)
                extra["reboot_required_after_restart"] = v.get("reboot_required")
        ready = lambda v: linked(v) and v.get("ready") and (v.get("position_quality") or {}).get("supports_tolerance")  # noqa: E731
        self.wait_vehicle(ready, 60)
        r = self.http.post("/api/v1/jobs", json={"scene_id": "sample", "localizer": {"name": "click",
                                                                                     "config": {"pixel": self.pixel}}})
        r.raise_for_status()
        job = self.wait_job(r.json()["id"], {"awaiting_confirmation", "failed"}, 120)
        release_p = (job.get("result") or {}).get("release_p_world")
        if job["state"] != "awaiting_confirmation":
            return {"status": f"plan_{job['state']}", "message": job.get("message")}, setup, 0, pid, release_p, extra
        extra["job_id"] = job["id"]
        r = self.http.post(f"/api/v1/jobs/{job['id']}/confirm", json={"plan_revision": job["revision"]})
        if r.status_code != 202:
            return {"status": f"confirm_{r.status_code}", "message": r.text[:300]}, setup, 0, pid, release_p, extra
        # the job (with its whole plan) once a second in flight: a planner's poll, not a load on the console
        job = self.wait_job(job["id"], {"done", "failed", "aborted", "interrupted"}, args.timeout, poll_s=1.0)
        res = (job.get("execution") or {}).get("result") or {"status": job["state"], "message": job.get("message")}
        rc = 0 if self.proc.poll() is None else self.proc.returncode  # the console must survive every run
        return res, setup, rc, pid, release_p, extra


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--via", choices=["cli", "console"], default="cli",
                    help="cli: `aermani-place execute` per run; console: one `serve`, REST Click jobs (default cli)")
    ap.add_argument("--instance", type=int, default=8, help="PX4 instance (1..9: UDP 14540+N)")
    ap.add_argument("--plan", default=None, help="PLAN.json (default: the sample task's, generated; cli only)")
    ap.add_argument("--out", default=str(ROOT / "build" / "bench_px4"))
    ap.add_argument("--timeout", type=float, default=180.0)
    ap.add_argument("--px4-param", action="append", default=[], metavar="NAME=VALUE",
                    help="set on PX4 before each flight (px4-cmd param set), e.g. for a tuning experiment")
    ap.add_argument("--px4-boot-param", action="append", default=[], metavar="NAME=VALUE",
                    help="like --px4-param, then PX4 is restarted in the same working directory (parameters read at boot)")
    ap.add_argument("--no-setup", action="store_true",
                    help="skip the one-time vehicle setup (execute --setup-only / POST /vehicle/setup, then a PX4 "
                         "restart when it asks for one)")
    ap.add_argument("extra", nargs="*", help="after --: more `execute` options (cli only)")
    args = ap.parse_args()
    if not (PX4_DIR / "start").exists():
        print(f"PX4 SITL not found at {PX4_DIR}", file=sys.stderr)
        return 2
    out = Path(args.out).resolve()  # the start script cds into its workdir
    out.mkdir(parents=True, exist_ok=True)
    plan = Path(args.plan) if args.plan else sample_plan(out)
    port = 14540 + args.instance
    rows = []
    console = None
    if args.via == "console":
        console = Console(out, f"udpin://127.0.0.1:{port}", PROFILE, out / "sample").start()
    print(f"nproc {os.cpu_count()}, load {os.getloadavg()[0]:.2f}; via {args.via}; plan {plan}")
    try:
        for k in range(args.runs):
            rows.append(one_run(args, k, out, plan, port, console))
    finally:
        if console is not None:
            console.stop()
    done = [r for r in rows if r["status"] == "done"]
    errs = [r["truth"]["release_error_m"] for r in done if r["truth"].get("judged")]
    summary = {"runs": len(rows), "via": args.via, "done": len(done), "crashes": sum(r["crashed"] for r in rows),
               "within_3cm_by_truth": sum(e <= 0.03 for e in errs),
               "within_3deg_by_truth": sum(r["truth"].get("release_yaw_error_deg", 99.0) <= 3.0 for r in done),
               "truth_release_yaw_error_deg_max": max((r["truth"].get("release_yaw_error_deg") or 0.0) for r in done) if done else None,
               "truth_release_error_m": {"max": max(errs) if errs else None, "median": float(np.median(errs)) if errs else None},
               "statuses": {s: sum(r["status"] == s for r in rows) for s in {r["status"] for r in rows}},
               "vehicle_rate_hz_min": min((r["setpoints_at_vehicle"]["rate_hz"] or 0) for r in rows),
               "vehicle_p99_ms_max": max((r["setpoints_at_vehicle"]["p99_ms"] or 0) for r in rows),
               "vehicle_max_gap_ms": max((r["setpoints_at_vehicle"]["max_gap_ms"] or 0) for r in rows),
               "console_reconnect_s_max": max((r.get("reconnect_s") or 0) for r in rows) if console else None,
               "nproc": os.cpu_count(), "extra_args": args.extra, "px4_params": args.px4_param,
               "px4_boot_params": args.px4_boot_param}
    (out / "summary.json").write_text(json.dumps({"summary": summary, "runs": rows}, indent=1))
    print(json.dumps(summary))
    return 0 if summary["done"] == summary["runs"] else 1


def one_run(args, k: int, out: Path, plan: Path, port: int, console) -> dict:
    wd = out / f"run{k:02d}"
    if wd.exists():
        subprocess.run(["rm", "-rf", str(wd)], check=True)
    load0 = os.getloadavg()[0]
    pid = start_px4(args.instance, wd)
    for nv in args.px4_param + args.px4_boot_param:
        name, value = nv.split("=", 1)
        subprocess.run([str(PX4_DIR / "px4-cmd"), str(wd), "param", "--instance", str(args.instance), "set", name, value],
                       check=True, capture_output=True)
    if args.px4_boot_param:  # parameters PX4 reads at boot only: restart it in the same working directory
        time.sleep(1.0)
        stop_px4(pid)
        pid = start_px4(args.instance, wd)
    t0 = time.monotonic()
    extra = {}
    started = [pid]

    def restart(ready: str) -> int:
        started.append(start_px4(args.instance, wd, ready=ready))
        return started[-1]
    try:
        if console is None:
            res, setup, rc, pid, release_p = fly_cli(args, plan, wd, pid, port)
        else:
            res, setup, rc, pid, release_p, extra = console.fly(args, wd, pid, restart, stop_px4)
    except Exception as e:  # noqa: BLE001 - one run's failure is a row, not the end of the batch
        res, setup, rc, release_p = {"status": "bench_error", "message": f"{type(e).__name__}: {e}"}, None, "error", None
        for p in started:
            stop_px4(p)
    wall = time.monotonic() - t0
    stop_px4(pid)
    logs = sorted(wd.glob("log/*/*.ulg"))
    release_yaw = json.loads(plan.read_text()).get("release_yaw_deg") if console is None else None
    truth = (judge(logs[-1], release_p, release_yaw_deg=release_yaw) if logs and release_p is not None
             else {"judged": False, "why": "no ulog or no plan"})
    crashed = isinstance(rc, int) and rc < 0 or rc == 139 or res.get("status") == "no_json"
    row = {"run": k, "status": res.get("status"), "rc": rc, "crashed": bool(crashed), "wall_s": round(wall, 1),
           "load_1min": round(load0, 2), "message": res.get("message"), **extra,
           "setup": setup, "reboot_required_after_flight": res.get("reboot_required"),
           "setpoints_at_vehicle": {"rate_hz": res.get("setpoint_rate_hz"), "p99_ms": res.get("setpoint_interval_p99_ms"),
                                    "max_gap_ms": res.get("max_gap_ms"), "measured_at": res.get("setpoint_measured_at")},
           "setpoints_sent": {"rate_hz": res.get("sent_rate_hz"), "p99_ms": res.get("sent_interval_p99_ms"),
                              "max_gap_ms": res.get("sent_max_gap_ms")},
           "release_p_planned": release_p,
           "release_error_executor_m": res.get("release_error_m"), "gates": res.get("gates"),
           "gripper": res.get("gripper"), "vehicle_worst_gaps": res.get("vehicle_worst_gaps"), "truth": truth}
    te = truth.get("release_error_m")
    ye = truth.get("release_yaw_error_deg")
    print(f"run {k}: {row['status']!s:<16} truth err {'-' if te is None else f'{te * 100:.1f} cm':>8}  "
          + ("" if ye is None else f"yaw err {ye:.2f} deg  ") +
          f"vehicle {row['setpoints_at_vehicle']['rate_hz']} Hz p99 {row['setpoints_at_vehicle']['p99_ms']} ms "
          f"gap {row['setpoints_at_vehicle']['max_gap_ms']} ms | sent gap {row['setpoints_sent']['max_gap_ms']} ms | "
          f"worst {(res.get('vehicle_worst_gaps') or [{}])[0]} | "
          f"wander {truth.get('truth_vs_setpoint_xy_max_3s_before_m')} | load {load0:.1f} | {wall:.0f} s"
          + (f" | reconnect {extra.get('reconnect_s')} s" if "reconnect_s" in extra else "")
          + ("" if row["status"] == "done" else f" | {str(row['message'])[:110]}"), flush=True)
    return row


if __name__ == "__main__":
    raise SystemExit(main())
