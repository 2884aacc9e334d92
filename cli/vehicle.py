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
    e.add_argument("--profile", default=None, metavar="FILE",
                   help="vehicle profile (TOML; or a shipped one by name: sim, px4-sitl); the flags below override "
                        "single fields of it. Without it: the built-in profile (the defaults shown)")
    e.add_argument("--connect", default=None, help="MAVLink URL (default udpin://0.0.0.0:14540)")
    e.add_argument("--yes", action="store_true", help="do not ask for confirmation")
    e.add_argument("--json", action="store_true", help="print the outcome as one JSON object")
    e.add_argument("--rate-hz", type=float, default=None, help="offboard setpoint rate (default 20)")
    e.add_argument("--connect-timeout", type=float, default=None, help="seconds to wait for the autopilot (default 10)")
    e.add_argument("--abort-action", choices=["hold", "climb"], default=None, help="what Ctrl-C / abort does (default hold)")
    e.add_argument("--end-action", choices=["hold", "land"], default=None, help="after the retract (default hold)")
    e.add_argument("--safe-z", type=float, default=None, help="gripper altitude (world z) an abort climb goes to (default 2)")
    e.add_argument("--fence", type=float, nargs=6, metavar=("XMIN", "YMIN", "ZMIN", "XMAX", "YMAX", "ZMAX"),
                   default=None, help="geofence box in world metres (default -10 -10 -0.1 10 10 6)")
    e.add_argument("--max-speed", type=float, default=None, help="m/s; the whole plan is checked before arming (default 2)")
    e.add_argument("--gripper-offset", type=float, default=None,
                   help="gripper point this far below the body (m, default 0.35)")
    e.add_argument("--gripper-instance", type=int, default=None, help="DO_GRIPPER instance (default 1)")
    e.add_argument("--home", type=float, nargs=3, default=None, metavar=("X", "Y", "Z"),
                   help="vehicle home (local NED origin) in world metres (default 0 0 0)")
    e.add_argument("--pose-source", default=None,
                   help="where the position comes from: 'vehicle' (the autopilot's own estimate, default), "
                        "'sitl-truth' (PX4 SITL ground truth as motion capture), 'udp-pose' (a mocap/VIO bridge); "
                        "an external source also sets the EKF2 parameters it needs")
    e.add_argument("--pose-noise", type=float, default=None, help="sitl-truth: position noise 1-sigma (m, default 0.002)")
    e.add_argument("--pose-port", type=int, default=None, help="udp-pose: UDP port the bridge sends to (default 14600)")
    e.add_argument("--no-ekf2-params", action="store_true", help="do not set the pose source's EKF2 parameters")
    e.add_argument("--setup-only", action="store_true",
                   help="connect, start the pose source and set its vehicle parameters, then stop without arming; "
                        "those the autopilot reads at boot (reboot_required in the JSON) need a reboot before the flight")
    e.add_argument("--placement-tolerance", type=float, default=None,
                   help="m; refuse before arming when the position estimate cannot release this close (default 0.03)")
    e.add_argument("--gate-sigma", type=float, default=None, help="gates are at least this many sigma of the estimate (default 2)")
    e.add_argument("--release-tolerance", type=float, default=None, help="m; release gate before widening to the estimate (default 0.01)")
    e.add_argument("--approach-tolerance", type=float, default=None, help="m; settle gate before widening to the estimate (default 0.05)")
    e.add_argument("--settle-wait", type=float, default=None, help="s at the approach pose before giving up (default 6)")
    e.add_argument("--release-wait", type=float, default=None, help="s at the release point before giving up (default 4)")
    e.add_argument("--release-dwell", type=float, default=None,
                   help="s the release gate must hold unbroken before the gripper opens (default 0.3)")
    e.add_argument("--accel-feedforward", action=argparse.BooleanOptionalAction, default=None,
                   help="send the plan's acceleration with each setpoint (off by default; see docs/vehicle.md)")
    e.add_argument("--tracking-error-max", type=float, default=None, help="m in descent before abort + climb (default 0.15)")
    e.add_argument("--no-position-check", action="store_true",
                   help="fly on the gates even when the estimate cannot support the tolerance (not recommended)")
    e.set_defaults(func=_execute)

    vp = sub.add_parser("vehicle-profile", help="check a vehicle profile (TOML)",
                        description="Vehicle profiles: one TOML file per vehicle (vehicle/profiles/ has sim, px4-sitl "
                                    "and a commented lab example).")
    vps = vp.add_subparsers(dest="profile_command", metavar="ACTION")
    vps.required = True
    c = vps.add_parser("check", help="print the resolved profile as JSON, or name the bad field (exit 2)")
    c.add_argument("file", help="profile TOML (or a shipped one by name: sim, px4-sitl)")
    c.set_defaults(func=_profile_check)


# execute's flags -> the profile field each one overrides (only flags given on the command line do)
FLAG_FIELDS = {
    "connect": "connection.url",
    "connect_timeout": "connection.connect_timeout_s",
    "rate_hz": "stream.setpoint_rate_hz",
    "abort_action": "abort.action",
    "end_action": "landing.after_retract",
    "safe_z": "abort.safe_z_world_m",
    "max_speed": "limits.max_speed_m_s",
    "gripper_instance": "gripper.instance",
    "placement_tolerance": "placement.tolerance_m",
    "gate_sigma": "placement.gate_sigma_k",
    "release_tolerance": "placement.release.tolerance_m",
    "approach_tolerance": "placement.settle.tolerance_m",
    "settle_wait": "placement.settle.wait_s",
    "release_wait": "placement.release.wait_s",
    "release_dwell": "placement.release.dwell_s",
    "accel_feedforward": "stream.acceleration_feedforward",
    "tracking_error_max": "limits.tracking_error_max_m",
}


def profile_overrides(args, profile) -> dict:
    """The profile fields the command line sets, as executor_config's overrides."""
    out = {field: getattr(args, flag) for flag, field in FLAG_FIELDS.items() if getattr(args, flag, None) is not None}
    if args.fence is not None:
        f = [float(x) for x in args.fence]
        out["geofence"] = {"shape": "box", "min_xy_m": f[0:2], "max_xy_m": f[3:5], "floor_m": f[2], "ceiling_m": f[5]}
    if args.gripper_offset is not None:
        out["gripper.p_body_gripper_m"] = (0.0, 0.0, -abs(args.gripper_offset))
    if args.home is not None:
        out["frame.home_world_m"] = tuple(args.home)
    source = profile.pose_source.name
    options = dict(profile.pose_source.options)
    if args.pose_source is not None and args.pose_source != source:
        source, options = args.pose_source, {}  # the profile's options belong to its own source
        out["pose_source.name"] = source
    if args.pose_noise is not None and source == "sitl-truth":
        options["sigma_m"] = args.pose_noise
    if args.pose_port is not None and source == "udp-pose":
        options["port"] = args.pose_port
    if options != dict(profile.pose_source.options):
        out["pose_source.options"] = options
    if args.no_ekf2_params:
        out["pose_source.set_ekf2_params"] = False
    if args.no_position_check:
        out["placement.require_position_quality"] = False
    return out


def _profile_check(args) -> int:
    from vehicle.profile import ProfileError, load_profile
    try:
        prof = load_profile(args.file)
    except ProfileError as e:
        print(f"vehicle-profile: {e.message}", file=sys.stderr)
        return 2
    print(json.dumps(prof.to_json(), indent=2))
    return 0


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

    # the profile first: a bad one is refused before anything is read, connected or armed
    profile, cfg, code = _config(args)
    if cfg is None:
        return code
    plan, code = _read_plan(args)
    if plan is None:
        return code
    ex = Executor(cfg)
    try:
        ex.check_plan(plan)  # refuse a bad plan before connecting or asking anyone
    except VehicleError as e:
        return _fail(args, str(e.vehicle_status), e.message, 1)
    g = ex.gates()
    print(f"plan check: ok (fence, speed); profile {profile.name}; pose source {cfg.pose_source}; gates: settle {g.approach_tolerance_m * 100:.1f} cm "
          f"/ {g.approach_max_speed_m_s:.2f} m/s, release {g.release_tolerance_m * 100:.1f} cm / "
          f"{g.release_max_speed_m_s:.2f} m/s, placement tolerance {g.placement_tolerance_m * 100:.1f} cm at "
          f"{g.k_sigma:g} sigma of the estimate (widened to the vehicle's covariance once connected)", file=sys.stderr)
    if not args.yes and not args.setup_only and not _confirmed(args, plan, cfg, profile):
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
    """(profile, ExecutorConfig, 0) from --profile (or the built-in one) and the flags given, or
    (None, None, exit code) after naming the bad field."""
    from vehicle.profile import ProfileError, default_profile, executor_config, load_profile

    try:
        profile = load_profile(args.profile) if args.profile else default_profile()
        return profile, executor_config(profile, profile_overrides(args, profile)), 0
    except ProfileError as e:
        return None, None, _fail(args, "invalid_profile", e.message, 2)


def _confirmed(args, plan, cfg, profile) -> bool:
    rp = [round(float(x), 3) for x in plan.release_p_world]
    print(f"About to fly a {plan.duration_s:.1f} s placement on {cfg.connection_url} (profile {profile.name}), "
          f"releasing at {rp}.", file=sys.stderr)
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
