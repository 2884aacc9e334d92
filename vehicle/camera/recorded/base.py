"""A recording (bag, MCAP, TUM folder) as indexed streams, and the one step that turns it into a
captured frame: match by timestamp, register depth when needed, place the camera. The readers
(rosbag.py, tum.py) fill a Recording; everything after that is shared and pure."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Literal

import numpy as np

from pipeline.geometry import CameraIntrinsics, validate_pose
from pipeline.pose_stream import PoseSample

from ..base import CameraFrame
from .errors import RecordingError
from .match import DEFAULT_MAX_SKEW_S, match_frame, needs_registration, pose_at, register_depth

PoseFrame = Literal["camera", "body"]


@dataclass(eq=False)
class Recording:
    path: str
    kind: str                                  # ros1 | ros2 | mcap | tum
    colour_times_s: np.ndarray                 # ascending stamps of the colour images
    depth_times_s: np.ndarray
    load_colour: Callable[[int], np.ndarray]   # index -> uint8 HxWx3 RGB
    load_depth: Callable[[int], tuple[np.ndarray, float | None]]  # index -> (raw, PNG value per metre | None)
    K_colour: CameraIntrinsics
    poses: list[PoseSample]
    pose_frame: PoseFrame                      # whose pose the stream gives
    topics: dict[str, str] = field(default_factory=dict)   # role -> topic / file it was read from
    K_depth: CameraIntrinsics | None = None
    T_colour_depth: np.ndarray | None = None   # the depth camera in the colour camera's frame
    close: Callable[[], None] = lambda: None
    # a reader that indexes only a window of the recording around a frame (bags: reading every image
    # to list its stamps costs a pass over the whole file): at_s -> the Recording of that window
    narrow: Callable[[float], "Recording"] | None = None
    t_first_s: float | None = None             # the whole recording's first / last colour stamps
    t_last_s: float | None = None              # (None: the lists above are the whole recording)
    all_poses: Callable[[], list[PoseSample]] | None = None   # a windowed reader's whole pose stream

    def pose_stream(self) -> list[PoseSample]:
        return self.all_poses() if self.all_poses is not None else self.poses


@dataclass(frozen=True, eq=False)
class CapturedFrame:
    color: np.ndarray                          # uint8 HxWx3 RGB
    depth_raw: np.ndarray                      # uint16 (value / depth_scale = metres) or float32 metres
    depth_scale: float | None                  # None: depth_raw is float metres
    intrinsics: CameraIntrinsics
    T_world_cam: np.ndarray
    t_s: float                                 # the colour frame's stamp
    skew_s: float                              # depth stamp - colour stamp
    registered: bool                           # depth was re-projected onto the colour camera
    report: dict

    @property
    def depth_m(self) -> np.ndarray:
        d = self.depth_raw.astype(np.float32)
        return d if self.depth_scale is None else d / np.float32(self.depth_scale)

    def camera_frame(self, seq: int = 0, source: str = "recording") -> CameraFrame:
        return CameraFrame(self.color, self.depth_m, self.intrinsics, self.t_s, seq, source,
                           meta={"T_world_cam": self.T_world_cam, "skew_s": self.skew_s, **self.report})


def take_frame(rec: Recording, at_s: float = 0.0, T_body_cam: np.ndarray | None = None,
               max_skew_s: float = DEFAULT_MAX_SKEW_S) -> CapturedFrame:
    """The recording's frame `at_s` seconds after its first colour frame (the nearest one)."""
    if rec.narrow is not None:
        rec = rec.narrow(at_s)
    depth_topic = rec.topics.get("depth", "depth")
    pose_topic = rec.topics.get("pose", "pose")
    m = match_frame(rec.colour_times_s, rec.depth_times_s, at_s, max_skew_s, depth_topic, rec.t_first_s, rec.t_last_s)
    T = pose_at(rec.poses, m.t_s, pose_topic)
    if rec.pose_frame == "body":
        if T_body_cam is None:
            raise RecordingError("no_extrinsics", f"{pose_topic} gives the vehicle body's pose; placing the camera "
                                                  "needs the vehicle profile's [camera] T_body_cam (--profile FILE)")
        T = T @ validate_pose(T_body_cam, "T_body_cam")
    colour = rec.load_colour(m.colour_index)
    K = rec.K_colour
    if colour.shape[:2] != (K.height, K.width):
        raise RecordingError("size_mismatch", f"{rec.topics.get('colour', 'colour')} is {colour.shape[1]}x"
                                              f"{colour.shape[0]} but its camera info says {K.width}x{K.height}")
    raw, scale = rec.load_depth(m.depth_index)
    registered = needs_registration(rec.K_depth, K, rec.T_colour_depth, raw.shape[:2])
    if registered:
        if rec.K_depth is None or (raw.shape[1], raw.shape[0]) != (rec.K_depth.width, rec.K_depth.height):
            raise RecordingError("size_mismatch", f"{depth_topic} is {raw.shape[1]}x{raw.shape[0]}, not the size its "
                                                  "camera info gives")
        d_m = raw.astype(np.float32) / np.float32(scale) if scale else raw.astype(np.float32)
        T_cd = np.eye(4) if rec.T_colour_depth is None else rec.T_colour_depth
        raw, scale = register_depth(d_m, rec.K_depth, K, T_cd), None
    elif raw.shape[:2] != colour.shape[:2]:
        raise RecordingError("size_mismatch", f"depth ({depth_topic}) is {raw.shape[1]}x{raw.shape[0]} and colour "
                                              f"{colour.shape[1]}x{colour.shape[0]}, and the recording has no depth "
                                              "camera info (and depth->colour extrinsics) to register them: record "
                                              "the aligned depth topic or the depth camera_info and tf_static")
    first = rec.colour_times_s[0] if rec.t_first_s is None else rec.t_first_s
    ct = rec.colour_times_s
    next_t = ct[m.colour_index + 1] if m.colour_index + 1 < len(ct) else None
    report = {"source": rec.path, "kind": rec.kind, "topics": dict(rec.topics), "pose_frame": rec.pose_frame,
              "t_s": m.t_s, "at_s": float(m.t_s - first), "skew_ms": round(m.skew_s * 1000, 3),
              "next_at_s": None if next_t is None else float(next_t - first), "registered": registered}
    return CapturedFrame(colour, raw, scale, K, T, m.t_s, m.skew_s, registered, report)


def profile_frames(profile: str | None) -> tuple[np.ndarray | None, np.ndarray | None]:
    """(T_world_home, T_body_cam) of a vehicle profile (None, None without one)."""
    if profile is None:
        return None, None
    from vehicle import frames
    from vehicle.profile import load_profile
    p = load_profile(profile)
    return frames.home_pose(p.frame.home_world_m, p.frame.home_yaw_deg), (p.camera.T() if p.camera else None)
