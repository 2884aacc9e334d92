"""A camera frame -> a pipeline scene. Pure: T_world_cam = T_world_body(t_image) @ T_body_cam, the
body pose from the vehicle's own pose stream at the frame's timestamp (never a simulator's truth)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from pipeline.geometry import RGBDFrame, validate_pose
from pipeline.pose_stream import PoseLookup, PoseSample, body_pose_at

from .base import CameraFrame

DEFAULT_MAX_POSE_AGE_S = 0.05   # 2.5 cm at 0.5 m/s: the most a held (not bracketed) pose may lag


@dataclass(frozen=True, eq=False)
class CapturedScene:
    frame: RGBDFrame               # what the pipeline runs on
    t_s: float                     # the image's time on the vehicle's clock
    T_world_body: np.ndarray
    lookup: PoseLookup
    source: str


def frame_to_scene(frame: CameraFrame, poses: Sequence[PoseSample], T_body_cam: np.ndarray,
                   max_pose_age_s: float = DEFAULT_MAX_POSE_AGE_S, name: str = "scene") -> CapturedScene:
    """Raises pipeline.pose_stream.PoseLookupError (reason: pose_stale, outside_stream,
    estimator_reset) when the stream cannot place the frame."""
    T_body_cam = validate_pose(T_body_cam, "T_body_cam")
    lk = body_pose_at(poses, frame.t_s, max_pose_age_s)
    T_world_cam = lk.T_world_body @ T_body_cam
    rgbd = RGBDFrame(frame.color, frame.depth_m, frame.intrinsics, T_world_cam, name=name)
    return CapturedScene(rgbd, frame.t_s, lk.T_world_body, lk, frame.source)


def capture_scene(source, poses, T_body_cam: np.ndarray, max_pose_age_s: float = DEFAULT_MAX_POSE_AGE_S,
                  grab_timeout_s: float = 2.0, pose_wait_s: float = 0.2, name: str = "scene") -> CapturedScene:
    """The I/O edge of a capture: a frame from `source` (a CameraSource), then up to pose_wait_s for
    the pose stream (`poses`, a PoseBuffer) to reach the frame's time - a pose usually arrives a
    few ms after the image - then frame_to_scene. Blocking: call it off the event loop."""
    frame = source.grab(grab_timeout_s)
    return frame_to_scene(frame, poses.wait_covering(frame.t_s, pose_wait_s), T_body_cam, max_pose_age_s, name)
