"""The simulated camera's figures: render fps at 640x480 on one core (raycast + shading + the stereo
sensor model), the same through the camera's TCP port from its own process (as `sim-vehicle
--camera` runs it), and frame -> scene p50 (the pose lookup and
T_world_cam; and, beside it, with the pipeline's scene model built on the result).

    PYTHONPATH=. python scripts/bench_camera.py [--frames 40] [--cores 1]
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def pct(xs, q):
    return float(np.percentile(np.asarray(xs) * 1000.0, q))


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--cores", type=int, default=1, help="CPU cores the process may use (sched_setaffinity)")
    ap.add_argument("--size", type=int, nargs=2, default=(640, 480))
    a = ap.parse_args()
    all_cpus = sorted(os.sched_getaffinity(0))
    cpus = all_cpus[: a.cores]
    os.sched_setaffinity(0, cpus)

    from pipeline.bench.noise import StereoNoiseModel
    from pipeline.geometry import CameraIntrinsics
    from pipeline.pose_stream import PoseSample, matrix_to_quat
    from pipeline.scene_model import build_scene_model
    from vehicle.camera.scene import frame_to_scene
    from vehicle.camera.sim import SimCamera
    from vehicle.sim.camera import CameraProcess, SimCameraRig, SimWorld, default_T_body_cam, world_parts

    w, h = a.size
    intr = CameraIntrinsics(fx=0.9 * w, fy=0.9 * w, cx=(w - 1) / 2, cy=(h - 1) / 2, width=w, height=h)
    T_world_body = np.eye(4)
    T_world_body[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]   # the sim's yaw 0: forward = north
    T_world_body[:3, 3] = (0.0, 0.0, 2.35)
    clock = {"t": 0.0}
    world = SimWorld(world_parts("sample"))
    rig = SimCameraRig(world, lambda: (clock["t"], T_world_body), default_T_body_cam(), intr, StereoNoiseModel())
    rig.capture()  # build the raycasting scene outside the timing

    render, render_cpu = [], []
    for _ in range(a.frames):
        t, c = time.perf_counter(), time.process_time()
        frame = rig.capture()
        render.append(time.perf_counter() - t)
        render_cpu.append(time.process_time() - c)

    # as the sim runs it: the camera in its own process (inheriting the pinned core), the consumer
    # (this process) free to use the others
    proc = CameraProcess("sample", default_T_body_cam(), intr, "stereo")
    proc.wait_ready()
    proc.publish_pose(0.0, T_world_body)
    os.sched_setaffinity(0, all_cpus)
    grab = []
    with SimCamera(proc.port) as cam:
        cam.grab()
        for _ in range(a.frames):
            t = time.perf_counter()
            frame = cam.grab()
            grab.append(time.perf_counter() - t)
    proc.close()

    # a 50 Hz pose stream around the frame (the sim's ODOMETRY rate)
    q = matrix_to_quat(T_world_body[:3, :3])
    poses = [PoseSample(frame.t_s - 1.0 + i * 0.02, T_world_body[:3, 3] + [0.01 * i, 0, 0], q) for i in range(60)]
    to_scene, with_model = [], []
    for _ in range(a.frames):
        t = time.perf_counter()
        sc = frame_to_scene(frame, poses, default_T_body_cam())
        to_scene.append(time.perf_counter() - t)
        build_scene_model(sc.frame)
        with_model.append(time.perf_counter() - t)

    print(f"cores: {cpus}  frames: {a.frames}  size: {w}x{h}  load average: {os.getloadavg()[0]:.1f} "
          f"on {len(all_cpus)} cores")
    print(f"render (raycast + shade + stereo noise): {1.0 / np.median(render):.1f} fps  "
          f"p50 {pct(render, 50):.1f} ms  p90 {pct(render, 90):.1f} ms")
    print(f"render CPU time per frame (load-independent): p50 {pct(render_cpu, 50):.1f} ms "
          f"= {1.0 / np.median(render_cpu):.1f} frames/s of one core")
    print(f"grab over 127.0.0.1 TCP (camera process on {cpus}, render + wire): {1.0 / np.median(grab):.1f} fps  "
          f"p50 {pct(grab, 50):.1f} ms  p90 {pct(grab, 90):.1f} ms")
    print(f"frame -> scene (pose lookup + T_world_cam + RGBDFrame): p50 {pct(to_scene, 50):.2f} ms  "
          f"p90 {pct(to_scene, 90):.2f} ms")
    print(f"frame -> scene + build_scene_model: p50 {pct(with_model, 50):.1f} ms  p90 {pct(with_model, 90):.1f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
