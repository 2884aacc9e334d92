"""`aermani-place sim-vehicle` and `aermani-place execute PLAN.json`."""
from __future__ import annotations

import argparse
import json
import sys


def register(sub) -> None:
    from vehicle.sim.cli import add_arguments  # light: argparse only, no MAVSDK or pymavlink

    p = sub.add_parser("sim-vehicle", help="run the simulated PX4 quadrotor (MAVLink over UDP)",
                       description="Simulated PX4 quadrotor: sends MAVLink to 127.0.0.1:PORT, where MAVSDK listens "
                                   "(connect with udpin://0.0.0.0:PORT). Prints JSON-line events (release, rest position).")
    add_arguments(p)
    p.set_defaults(func=_sim_vehicle)

    e = sub.add_parser("execute", help="fly a PLAN.json (from `place --json`) on a PX4 vehicle through MAVSDK",
                       description="Fly the placement plan: takeoff if landed, path, descent, release, retract, hold. "
                                   "Asks for confirmation unless --yes. Prints one JSON object with --json.")
    e.add_argument("plan", help="PLAN.json: the JSON `aermani-place place TASK --json` prints ('-' for stdin)")
    e.add_argument("--connect", default="udpin://0.0.0.0:14540", help="MAVLink URL (default udpin://0.0.0.0:14540)")
    e.add_argument("--yes", action="store_true", help="do not ask for confirmation")
    e.add_argument("--json", action="store_true", help="print the outcome as one JSON object")
    e.add_argument("--rate-hz", type=float, default=20.0, help="offboard setpoint rate (default 20)")
    e.add_argument("--connect-timeout", type=float, default=10.0, help="seconds to wait for the autopilot")
    e.add_argument("--abort-action", choices=["hold", "climb"], default="hold", help="what Ctrl-C / abort does")
    e.add_argument("--end-action", choices=["hold", "land"], default="hold", help="after the retract")
    e.add_argument("--safe-z", type=float, default=2.0, help="gripper altitude (world z) an abort climb goes to")
    e.add_argument("--fence", type=float, nargs=6, metavar=("XMIN", "YMIN", "ZMIN", "XMAX", "YMAX", "ZMAX"),
                   default=None, help="geofence box in world metres (default -10 -10 -0.1 10 10 6)")
    e.add_argument("--max-speed", type=float, default=2.0, help="m/s; the whole plan is checked before arming")
    e.add_argument("--gripper-offset", type=float, default=0.35, help="gripper point this far below the body (m)")
    e.add_argument("--gripper-instance", type=int, default=1)
    e.add_argument("--home", type=float, nargs=3, default=(0.0, 0.0, 0.0), metavar=("X", "Y", "Z"),
                   help="vehicle home (local NED origin) in world metres")
    e.add_argument("--pose-source", default="vehicle",
                   help="where the position comes from: 'vehicle' (the autopilot's own estimate, default), "
                        "'sitl-truth' (PX4 SITL ground truth as motion capture), 'udp-pose' (a mocap/VIO bridge); "
                        "an external source also sets the EKF2 parameters it needs")
    e.add_argument("--pose-noise", type=float, default=None, help="sitl-truth: position noise 1-sigma (m, default 0.002)")
    e.add_argument("--pose-port", type=int, default=None, help="udp-pose: UDP port the bridge sends to (default 14600)")
    e.add_argument("--no-ekf2-params", action="store_true", help="do not set the pose source's EKF2 parameters")
    e.add_argument("--setup-only", action="store_true",
                   help="connect, start the pose source and set its vehicle parameters, then stop without arming; "
                        "those the autopilot reads at boot (reboot_required in the JSON) need a reboot before the flight")
    e.add_argument("--placement-tolerance", type=float, default=0.03,
                   help="m; refuse before arming when the position estimate cannot release this close (default 0.03)")
    e.add_argument("--gate-sigma", type=float, default=2.0, help="gates are at least this many sigma of the estimate")
    e.add_argument("--release-tolerance", type=float, default=0.01, help="m; release gate before widening to the estimate")
    e.add_argument("--approach-tolerance", type=float, default=0.05, help="m; settle gate before widening to the estimate")
    e.add_argument("--settle-wait", type=float, default=6.0, help="s at the approach pose before giving up")
    e.add_argument("--release-wait", type=float, default=4.0, help="s at the release point before giving up")
    e.add_argument("--release-dwell", type=float, default=0.3,
                   help="s the release gate must hold unbroken before the gripper opens (default 0.3)")
    e.add_argument("--accel-feedforward", action="store_true",
                   help="send the plan's acceleration with each setpoint (off by default; see docs/vehicle.md)")
    e.add_argument("--tracking-error-max", type=float, default=0.15, help="m in descent before abort + climb")
    e.add_argument("--no-position-check", action="store_true",
                   help="fly on the gates even when the estimate cannot support the tolerance (not recommended)")
    e.set_defaults(func=_execute)


def _pose_options(args) -> dict:
    opts = {}
    if args.pose_noise is not None and args.pose_source == "sitl-truth":
        opts["sigma_m"] = args.pose_noise
    if args.pose_port is not None and args.pose_source == "udp-pose":
        opts["port"] = args.pose_port
    return opts


def _sim_vehicle(args) -> int:
    from vehicle.sim.cli import run_from_args
    return run_from_args(args)


def _fail(args, status: str, message: str, code: int) -> int:
    if args.json:
        print(json.dumps({"status": status, "message": message, "release_p_world": None, "release_error_m": None,
                          "setpoint_rate_hz": 0.0, "setpoint_interval_p99_ms": 0.0, "max_gap_ms": 0.0, "duration_s": 0.0}))
    print(f"execute: {message}", file=sys.stderr)
    return code


def _execute(args) -> int:
    from vehicle.executor import Executor
    from vehicle.safety import VehicleError

    plan, code = _read_plan(args)
    if plan is None:
        return code
    cfg, code = _config(args)
    if cfg is None:
        return code
    ex = Executor(cfg)
    try:
        ex.check_plan(plan)  # refuse a bad plan before connecting or asking anyone
    except VehicleError as e:
        return _fail(args, str(e.vehicle_status), e.message, 1)
    g = ex.gates()
    print(f"plan check: ok (fence, speed); pose source {args.pose_source}; gates: settle {g.approach_tolerance_m * 100:.1f} cm "
          f"/ {g.approach_max_speed_m_s:.2f} m/s, release {g.release_tolerance_m * 100:.1f} cm / "
          f"{g.release_max_speed_m_s:.2f} m/s, placement tolerance {g.placement_tolerance_m * 100:.1f} cm at "
          f"{g.k_sigma:g} sigma of the estimate (widened to the vehicle's covariance once connected)", file=sys.stderr)
    if not args.yes and not args.setup_only and not _confirmed(args, plan):
        return _fail(args, "not_confirmed", "not confirmed: nothing was armed or moved", 1)
    import asyncio
    out = asyncio.run(_connect_and_fly(ex, plan, args))
    if "setpoint_rate_hz" not in out:
        return _fail(args, out["status"], out["message"], 1)
    return _report(args, out)


def _read_plan(args):
    """(Trajectory, 0) from the PLAN.json `place --json` printed, or (None, exit code) after saying why."""
    from pipeline.errors import InputError
    from pipeline.trajectory import Trajectory
    from vehicle.status import VehicleStatus

    try:
        text = sys.stdin.read() if args.plan == "-" else open(args.plan, encoding="utf-8").read()
        doc = json.loads(text)
    except (OSError, ValueError) as e:
        return None, _fail(args, str(VehicleStatus.INVALID_PLAN), f"cannot read {args.plan}: {e}", 2)
    if not isinstance(doc, dict) or doc.get("status") != "ok":
        st = doc.get("status") if isinstance(doc, dict) else None
        return None, _fail(args, str(VehicleStatus.INVALID_PLAN),
                           f"the plan's status is {st!r}, not 'ok': nothing to fly (re-run `place` and fix the failure first)", 2)
    try:
        return Trajectory.from_plan_json(doc), 0
    except InputError as e:
        return None, _fail(args, str(VehicleStatus.INVALID_PLAN), f"invalid plan: {e}", 2)


def _config(args):
    """(ExecutorConfig, 0) from the options, or (None, exit code) after saying why."""
    from vehicle import frames
    from vehicle.config import ExecutorConfig
    from vehicle.pose import available
    from vehicle.safety import Geofence
    from vehicle.status import VehicleStatus

    try:
        cfg = ExecutorConfig(connection_url=args.connect, connect_timeout_s=args.connect_timeout,
                             setpoint_rate_hz=args.rate_hz, abort_action=args.abort_action, end_action=args.end_action,
                             safe_z_world=args.safe_z, max_speed_m_s=args.max_speed,
                             p_body_gripper=(0.0, 0.0, -abs(args.gripper_offset)), gripper_instance=args.gripper_instance,
                             T_world_home=frames.home_pose(args.home),
                             geofence=Geofence(tuple(args.fence[:3]), tuple(args.fence[3:])) if args.fence else Geofence(),
                             pose_source=args.pose_source, pose_source_options=_pose_options(args),
                             set_ekf2_params=not args.no_ekf2_params, placement_tolerance_m=args.placement_tolerance,
                             gate_sigma_k=args.gate_sigma, release_tolerance_m=args.release_tolerance,
                             approach_tolerance_m=args.approach_tolerance, settle_wait_s=args.settle_wait,
                             release_wait_s=args.release_wait, release_dwell_s=args.release_dwell,
                             acceleration_feedforward=args.accel_feedforward, tracking_error_max_m=args.tracking_error_max,
                             require_position_quality=not args.no_position_check)
    except ValueError as e:
        return None, _fail(args, str(VehicleStatus.INVALID_PLAN), str(e), 2)
    if args.pose_source not in available():
        return None, _fail(args, str(VehicleStatus.POSE_SOURCE_FAILED),
                           f"unknown pose source {args.pose_source!r}; available: {', '.join(available())}", 2)
    return cfg, 0


def _confirmed(args, plan) -> bool:
    rp = [round(float(x), 3) for x in plan.release_p_world]
    print(f"About to fly a {plan.duration_s:.1f} s placement on {args.connect}, releasing at {rp}.", file=sys.stderr)
    print("Type 'yes' to arm and fly: ", end="", file=sys.stderr, flush=True)
    answer = sys.stdin.readline().strip().lower() if args.plan != "-" else ""
    return answer in ("y", "yes")


async def _connect_and_fly(ex, plan, args) -> dict:
    """Connect, then fly (or, with --setup-only, stop after the pose source's parameters). Ctrl-C aborts."""
    import asyncio
    import signal

    from vehicle.safety import VehicleError

    loop = asyncio.get_running_loop()
    try:
        loop.add_signal_handler(signal.SIGINT, ex.abort, "operator interrupt (Ctrl-C)")
    except (NotImplementedError, RuntimeError):
        pass
    async with ex:
        try:
            await ex.connect()
        except VehicleError as e:
            return {"status": str(e.vehicle_status), "message": e.message}
        if args.setup_only:
            need = ex.reboot_required
            return {"status": "setup", "setpoint_rate_hz": 0.0, "reboot_required": need,
                    "message": (f"vehicle parameters set; {', '.join(need)} take effect at the autopilot's next boot: "
                                "reboot it (PX4 SITL: restart it in the same working directory) before flying")
                    if need else "vehicle parameters set; nothing needs a reboot. Nothing was armed."}
        return (await ex.execute(plan)).to_json()


def _report(args, out: dict) -> int:
    from vehicle.status import VehicleStatus

    if out.get("reboot_required") and out["status"] != "setup":
        print(f"execute: warning: set {', '.join(out['reboot_required'])} on the vehicle; read at boot only - this flight "
              "used the old values: reboot the autopilot before the next one (or run --setup-only first)", file=sys.stderr)
    if args.json:
        print(json.dumps(out))
    elif out["status"] == "setup":
        print(f"setup: {out['message']}")
        return 0
    else:
        print(f"{out['status']}: {out['message']}")
        print(f"  release at {out['release_p_world']} (error {out['release_error_m']} m), "
              f"setpoints {out['setpoint_rate_hz']} Hz, p99 {out['setpoint_interval_p99_ms']} ms, "
              f"max gap {out['max_gap_ms']} ms, {out['duration_s']} s")
    return 0 if out["status"] in (str(VehicleStatus.DONE), "setup") else 1
