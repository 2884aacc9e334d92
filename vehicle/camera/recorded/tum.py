"""TUM RGB-D sequence folders (rgb.txt, depth.txt, groundtruth.txt) as a Recording.

groundtruth.txt is `timestamp tx ty tz qx qy qz qw`: the colour camera's optical centre in the
motion-capture world, quaternion scalar LAST (reordered here to the project's w, x, y, z). TUM's
camera axes are the optical ones the pipeline uses (x right, y down, z forward: TUM's own
generate_pointcloud.py back-projects X = (u - cx) Z / fx, Y = (v - cy) Z / fy), so the pose is
T_world_cam as it stands - no FLU/optical swap, no T_body_cam. TUM's world is the mocap's (z up in
the fr1/fr2 rooms). Depth PNGs are 16-bit, value / 5000 = metres (or the intrinsics file's
depth_scale). The folder carries no intrinsics: they come from --intrinsics FILE (fx, fy, cx, cy,
width, height, depth_scale - the JSON of ../shared/data/rgbd-real)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from pipeline.geometry import CameraIntrinsics
from pipeline.task import read_color

from .base import Recording
from .errors import RecordingError
from .match import sort_poses
from .messages import ros_pose_sample

TUM_DEPTH_SCALE = 5000.0


def is_tum_folder(path: Path) -> bool:
    return path.is_dir() and (path / "rgb.txt").is_file()


def read_list(path: Path, ncols: int, what: str) -> list[list[str]]:
    """A TUM list file: '#' comments, whitespace-separated columns, the first a time in seconds."""
    if not path.is_file():
        raise RecordingError({"depth": "no_depth", "pose": "no_pose"}.get(what, "no_colour"),
                             f"{path.parent} has no {path.name} (the {what} list of a TUM sequence)")
    rows = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        cols = line.split()
        if len(cols) < ncols:
            raise RecordingError("truncated", f"{path.name} line {n}: {ncols} columns expected, got {len(cols)} "
                                              f"({line!r}): the file is cut short")
        try:
            float(cols[0])
        except ValueError:
            raise RecordingError("unreadable", f"{path.name} line {n}: {cols[0]!r} is not a time in seconds") from None
        rows.append(cols)
    return sorted(rows, key=lambda r: float(r[0]))


def read_intrinsics(path: str | Path | None, folder: Path) -> tuple[CameraIntrinsics, float]:
    if path is None:
        raise RecordingError("no_camera_info", f"a TUM folder ({folder}) carries no intrinsics: pass --intrinsics FILE "
                                               "(a JSON with fx, fy, cx, cy, width, height, depth_scale)")
    p = Path(path)
    try:
        d = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise RecordingError("no_camera_info", f"--intrinsics {p}: cannot read it as JSON ({e})") from None
    return CameraIntrinsics.from_dict(d, f"--intrinsics {p.name}"), float(d.get("depth_scale", TUM_DEPTH_SCALE))


def open_tum(folder: Path, intrinsics: str | Path | None) -> Recording:
    K, scale = read_intrinsics(intrinsics, folder)
    rgb = read_list(folder / "rgb.txt", 2, "colour")
    depth = read_list(folder / "depth.txt", 2, "depth")
    gt = read_list(folder / "groundtruth.txt", 8, "pose")
    poses = []
    for r in gt:
        v = [float(x) for x in r[:8]]
        poses.append(ros_pose_sample(v[0], v[1:4], v[4:8]))

    def colour(i: int) -> np.ndarray:
        return read_color(folder / rgb[i][1], f"rgb.txt {rgb[i][1]}")

    def depth_img(j: int) -> tuple[np.ndarray, float]:
        import cv2
        p = folder / depth[j][1]
        raw = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        if raw is None:
            raise RecordingError("truncated", f"depth.txt names {depth[j][1]}, which is missing or not a readable PNG")
        if raw.dtype != np.uint16 or raw.ndim != 2:
            raise RecordingError("unknown_encoding", f"{depth[j][1]} is {raw.dtype} {raw.shape}, not a 16-bit "
                                                     "single-channel depth PNG")
        return raw, scale

    return Recording(str(folder), "tum", np.array([float(r[0]) for r in rgb]), np.array([float(r[0]) for r in depth]),
                     colour, depth_img, K, sort_poses(poses), "camera",
                     {"colour": "rgb.txt", "depth": "depth.txt", "pose": "groundtruth.txt",
                      "colour_info": str(intrinsics)})
