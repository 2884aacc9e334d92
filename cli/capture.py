"""`aermani-place capture SOURCE --out TASK_DIR`: one frame of a recording or a live camera as a
task directory the pipeline reads (pipeline/task.py), saying which topics and which skew it used.

SOURCE: a ROS 1 .bag, a ROS 2 bag folder / .db3, an .mcap, a TUM RGB-D folder (vehicle/camera/
recorded), `realsense[:SERIAL]` or `sim` (live: the camera pose from the vehicle's ODOMETRY stream,
vehicle/camera/scene.py). Any refusal exits 2 and writes nothing: the task is written to a temporary
folder beside TASK_DIR and renamed into place only when complete."""
from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

EXIT_REFUSED = 2
FLOAT_DEPTH_SCALE = 5000.0     # 32FC1 / registered depth: 0.2 mm steps, up to 13.1 m in a 16-bit PNG


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("capture", help="write a task directory from a bag / MCAP / TUM folder / live camera",
                       description="Take one RGB-D frame (colour, depth matched by time, camera pose interpolated "
                                   "at the frame's time) and write it as a task directory's scene.")
    p.add_argument("source", help="bag / ROS 2 bag folder / .mcap / TUM folder, realsense[:SERIAL], or sim")
    p.add_argument("--out", type=Path, required=True, help="the task directory to write (must not exist)")
    p.add_argument("--at", type=float, default=0.0, metavar="SECONDS",
                   help="seconds after the recording's first colour frame (the nearest frame is taken; default 0)")
    p.add_argument("--profile", help="vehicle profile (name or TOML): its [camera] T_body_cam places a body pose, "
                                     "its [frame] places PX4's NED; live sources take its connection")
    p.add_argument("--intrinsics", type=Path, help="intrinsics JSON (fx, fy, cx, cy, width, height[, depth_scale]): "
                                                   "needed for a TUM folder, overrides a bag's colour CameraInfo")
    for role in ("colour", "depth", "colour-info", "depth-info", "pose"):
        p.add_argument(f"--{role}-topic", help=f"the {role.replace('-', ' ')} topic when the recording has several")
    p.add_argument("--pose-child", help="TF: the child frame whose pose to use (default: the colour camera's frame)")
    p.add_argument("--pose-frame", choices=("camera", "body"),
                   help="whose pose the pose topic gives (default: camera when its child frame is the colour "
                        "image's frame id, else body)")
    p.add_argument("--max-skew-ms", type=float, default=20.0, help="the most depth may lag or lead colour (20)")
    p.add_argument("--depth-scale", type=float, default=FLOAT_DEPTH_SCALE,
                   help="PNG value per metre for float (32FC1 / registered) depth; 16-bit depth keeps its own")
    p.add_argument("--instruction", default="place the object here", help="the task's instruction")
    p.add_argument("--sim-port", type=int, help="sim: the camera port of `python -m vehicle.sim --camera`")
    p.add_argument("--mavlink", help="live: the MAVSDK URL of the vehicle's pose stream (default: the profile's)")
    p.add_argument("--force", action="store_true", help="replace TASK_DIR if it exists")
    p.add_argument("--json", action="store_true", help="print the capture report as one JSON object")
    p.set_defaults(func=_capture)


def _fail(msg: str, as_json: bool) -> int:
    if as_json:
        print(json.dumps({"status": "refused", "message": msg}))
    else:
        print(f"error: {msg}", file=sys.stderr)
    return EXIT_REFUSED


def _capture(args) -> int:
    from pipeline.errors import AermaniError
    out: Path = args.out
    if out.exists() and not args.force:
        return _fail(f"{out} exists: choose another --out or pass --force", args.json)
    try:
        if args.source == "sim" or args.source.split(":", 1)[0] == "realsense":
            from vehicle.camera.live import capture_live
            cap = capture_live(args.source, args.profile, args.sim_port, args.mavlink)
        else:
            cap = _recorded(args)
        _write_atomically(cap, out, args)
    except AermaniError as e:
        return _fail(str(e), args.json)
    r = cap.report
    if args.json:
        print(json.dumps({"status": "ok", "out": str(out), **_jsonable(r)}))
    else:
        t = r.get("topics", {})
        print(f"captured {r.get('source')} ({r.get('kind')}) at {r.get('at_s', 0):.3f} s (t={r['t_s']:.6f})")
        for role in ("colour", "depth", "colour_info", "depth_info", "pose"):
            if t.get(role):
                print(f"  {role:12s} {t[role]}")
        print(f"  skew         {r.get('skew_ms', 0):+.2f} ms (depth - colour)"
              + ("; depth registered to colour" if r.get("registered") else ""))
        print(f"  pose         {r.get('pose_frame')} frame" + (" x T_body_cam" if r.get("pose_frame") == "body" else ""))
        print(f"-> {out}")
    return 0


def _recorded(args):
    from vehicle.camera.recorded import open_recording, take_frame
    from vehicle.camera.recorded.base import profile_frames
    T_wh, T_body_cam = profile_frames(args.profile)
    topics = {k: v for k in ("colour", "depth", "colour_info", "depth_info", "pose")
              if (v := getattr(args, f"{k}_topic")) is not None}
    rec = open_recording(args.source, intrinsics=args.intrinsics, topics=topics, T_world_home=T_wh,
                         pose_frame=args.pose_frame, pose_child=args.pose_child)
    try:
        return take_frame(rec, args.at, T_body_cam, args.max_skew_ms / 1000.0)
    finally:
        rec.close()


def task_doc(cap, name: str, instruction: str, depth_scale: float) -> dict:
    return {"task_id": name, "instruction": instruction,
            "scene": {"color": "scene_color.png", "depth": "scene_depth.png", "depth_scale": float(depth_scale),
                      "intrinsics": cap.intrinsics.to_dict(), "T_world_cam": cap.T_world_cam.tolist()},
            "capture": _jsonable(cap.report)}


def _write_atomically(cap, out: Path, args) -> None:
    import cv2
    import numpy as np
    from pipeline.task import TASK_FILE, write_color, write_depth
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        write_color(tmp / "scene_color.png", cap.color)
        if cap.depth_scale is not None and cap.depth_raw.dtype == np.uint16:
            scale = cap.depth_scale           # the recording's own integers, unchanged
            if not cv2.imwrite(str(tmp / "scene_depth.png"), cap.depth_raw):
                raise OSError(f"could not write {tmp / 'scene_depth.png'}")
        else:
            scale = args.depth_scale
            write_depth(tmp / "scene_depth.png", cap.depth_m, scale)
        (tmp / TASK_FILE).write_text(json.dumps(task_doc(cap, out.name, args.instruction, scale), indent=1))
        if out.exists():
            shutil.rmtree(out)
        os.rename(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _jsonable(d):
    import numpy as np
    if isinstance(d, dict):
        return {str(k): _jsonable(v) for k, v in d.items()}
    if isinstance(d, (list, tuple)):
        return [_jsonable(v) for v in d]
    if isinstance(d, np.ndarray):
        return d.tolist()
    if isinstance(d, (np.floating, np.integer, np.bool_)):
        return d.item()
    return d
