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
    cam = ap.add_argument_group("camera (off unless --camera)")
    cam.add_argument("--camera", action="store_true",
                     help="carry an RGB-D camera rendering the world; frames on 127.0.0.1 TCP (port in the `camera` event)")
    cam.add_argument("--camera-port", type=int, default=0, help="TCP port of the camera (0: any free one)")
    cam.add_argument("--camera-world", choices=["sample", "empty"], default="sample",
                     help="the meshes it sees (sample: the sample task's table and bins)")
    cam.add_argument("--camera-size", type=int, nargs=2, default=(640, 480), metavar=("W", "H"))
    cam.add_argument("--camera-noise", choices=["stereo", "none"], default="stereo",
                     help="stereo: ZED-like depth noise, holes and flying pixels (pipeline/bench/noise.py)")
    cam.add_argument("--camera-T-body-cam", type=float, nargs=16, default=None, metavar="T",
                     help="the camera's extrinsics T_body_cam, 16 numbers row-major (default: 45 deg down to the body's right = east)")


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
    world = camera = None
    if args.camera:
        from .camera import SimWorld, world_parts
        try:
            camera = start_camera(args)   # starts its process first: it loads while the vehicle builds its ground
        except ValueError as e:          # InputError: the extrinsics are not a rigid transform
            print(f"sim-vehicle: {e}", file=sys.stderr)
            return 2
        world = SimWorld(world_parts(args.camera_world))
    sim = SimVehicle(cfg, ground, on_event=on_event, world=world, camera=camera)
    if camera is not None:
        try:
            camera.publish_pose(*sim.true_pose())
            port = camera.wait_ready()
        except RuntimeError as e:
            print(f"sim-vehicle: {e}", file=sys.stderr)
            sim.close()
            return 2
        sim.emit("camera", port=port, width=args.camera_size[0], height=args.camera_size[1],
                 T_body_cam=[[round(float(v), 7) for v in row] for row in camera.T_body_cam])
    signal.signal(signal.SIGTERM, lambda *_: setattr(sim, "running", False))
    try:
        sim.run(args.duration)
    except KeyboardInterrupt:
        pass
    finally:
        if camera is not None:
            camera.close()
        sim.close()
    return 0


def start_camera(args):
    import numpy as np

    from pipeline.geometry import CameraIntrinsics, validate_pose

    from .camera import CameraProcess, default_T_body_cam
    w, h = args.camera_size
    f = 0.9 * w   # ~58 deg horizontal, like the sample task's camera
    intr = CameraIntrinsics(fx=f, fy=f, cx=(w - 1) / 2, cy=(h - 1) / 2, width=w, height=h)
    T_body_cam = default_T_body_cam() if args.camera_T_body_cam is None else \
        validate_pose(np.asarray(args.camera_T_body_cam, float).reshape(4, 4), "--camera-T-body-cam")
    return CameraProcess(args.camera_world, T_body_cam, intr, args.camera_noise, args.camera_port)
