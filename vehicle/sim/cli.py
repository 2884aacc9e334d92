"""`aermani-place sim-vehicle` / `python -m vehicle.sim`: the simulated vehicle's command line.
add_arguments is light (argparse only) so the CLI can list it without importing pymavlink."""
from __future__ import annotations

import json
import math
import sys


def main(argv: list[str] | None = None) -> int:
    import argparse
    ap = argparse.ArgumentParser(prog="sim-vehicle", description="Simulated PX4 quadrotor over MAVLink/UDP")
    add_arguments(ap)
    return run_from_args(ap.parse_args(argv))


def add_arguments(ap) -> None:
    ap.add_argument("--port", type=int, default=14540, help="ground-station UDP port to send to (MAVSDK listens there)")
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--scene", default=None, help="task directory: drop the released object onto its scene depth")
    ap.add_argument("--start", choices=["landed", "hover"], default="landed")
    ap.add_argument("--hover-alt", type=float, default=2.35, help="body altitude (m) when starting in hover")
    ap.add_argument("--wind", type=float, nargs=3, default=(0.0, 0.0, 0.0), metavar=("X", "Y", "Z"), help="steady wind in world, m/s")
    ap.add_argument("--gust", type=float, nargs=3, default=(0.0, 0.0, 0.0), metavar=("X", "Y", "Z"))
    ap.add_argument("--gust-below-z", type=float, default=-math.inf, help="gust acts while the gripper is below this world z")
    ap.add_argument("--deny-arming", action="store_true")
    ap.add_argument("--refuse-offboard", action="store_true")
    ap.add_argument("--ignore-command", type=int, action="append", default=[], help="MAV_CMD id never acknowledged")
    ap.add_argument("--gripper-delay", type=float, default=1.07, help="s from IN_PROGRESS to the final gripper ack (PX4: 1.07)")
    ap.add_argument("--gripper-deny", action="store_true", help="answer the gripper command DENIED after IN_PROGRESS")
    ap.add_argument("--takeoff-ramp", type=float, default=3.0, help="PX4 MPC_TKO_RAMP_T, s (0: lifts off at once)")
    ap.add_argument("--estimate-noise", type=float, default=0.0,
                    help="1-sigma (m) of the reported position's wander, like a GPS vehicle's EKF (e.g. 0.3)")
    ap.add_argument("--events", default=None, help="append JSON-line events to this file (default: stdout)")
    ap.add_argument("--duration", type=float, default=math.inf, help="stop after this many seconds")


def run_from_args(args) -> int:
    import signal

    from .config import SimConfig
    from .outcome import GroundModel
    from .vehicle_sim import SimVehicle
    ground = None
    if args.scene:
        from pipeline.task import load_task
        try:
            ground = GroundModel.from_frame(load_task(args.scene).scene)
        except Exception as e:  # noqa: BLE001 - report any load problem to the operator and stop
            print(f"sim-vehicle: cannot load scene {args.scene}: {e}", file=sys.stderr)
            return 2
    cfg = SimConfig(port=args.port, host=args.host, start=args.start, hover_alt_m=args.hover_alt,
                    wind_world=tuple(args.wind), gust_world=tuple(args.gust), gust_below_z_world=args.gust_below_z,
                    deny_arming=args.deny_arming, refuse_offboard=args.refuse_offboard,
                    ignore_commands=tuple(args.ignore_command), events_path=args.events,
                    gripper_delay_s=args.gripper_delay, gripper_result="denied" if args.gripper_deny else "accepted",
                    takeoff_ramp_s=args.takeoff_ramp, estimate_noise_m=args.estimate_noise)
    on_event = None if args.events else (lambda d: print(json.dumps(d), flush=True))
    sim = SimVehicle(cfg, ground, on_event=on_event)
    signal.signal(signal.SIGTERM, lambda *_: setattr(sim, "running", False))
    try:
        sim.run(args.duration)
    except KeyboardInterrupt:
        pass
    finally:
        sim.close()
    return 0
