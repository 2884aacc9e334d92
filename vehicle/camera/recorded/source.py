"""A recording opened by its path (open_recording) and played behind the CameraSource protocol
(RecordedCamera, the camera registry's "recording")."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.pose_stream import PoseSample

from ..base import CameraFrame
from .base import CapturedFrame, Recording, profile_frames, take_frame
from .errors import RecordingError
from .match import DEFAULT_MAX_SKEW_S


def open_recording(path: str | Path, intrinsics: str | Path | None = None, topics: dict[str, str] | None = None,
                   T_world_home: np.ndarray | None = None, pose_frame: str | None = None,
                   pose_child: str | None = None) -> Recording:
    """A bag (.bag), ROS 2 bag folder (metadata.yaml), .db3, .mcap or TUM folder (rgb.txt)."""
    from .tum import is_tum_folder, open_tum, read_intrinsics
    p = Path(path)
    if not p.exists():
        raise RecordingError("not_found", f"{p} does not exist")
    if is_tum_folder(p):
        return open_tum(p, intrinsics)
    if not (p.suffix in (".bag", ".mcap", ".db3") or (p.is_dir() and (p / "metadata.yaml").is_file())):
        raise RecordingError("unreadable", f"{p} is not a recording this reads: a ROS 1 .bag, a ROS 2 bag folder "
                                           "(metadata.yaml), a .db3 or .mcap file, or a TUM folder (rgb.txt)")
    from .rosbag import open_bag
    t = dict(topics or {})
    if intrinsics is not None:
        t["intrinsics_K"], _ = read_intrinsics(intrinsics, p)
    return open_bag(p, t, T_world_home, pose_frame, pose_child)


class RecordedCamera:
    """A recording behind the CameraSource protocol: `grab` plays its colour frames in order (the
    frame's recorded T_world_cam in frame.meta, its poses in `poses`), `frame_at` takes one by time."""

    name = "recording"

    def __init__(self, path: str, at_s: float = 0.0, profile: str | None = None, intrinsics: str | None = None,
                 max_skew_ms: float = DEFAULT_MAX_SKEW_S * 1000, topics: dict[str, str] | None = None):
        T_wh, self.T_body_cam = profile_frames(profile)
        self.recording = open_recording(path, intrinsics=intrinsics, topics=topics or {}, T_world_home=T_wh)
        self.max_skew_s = max_skew_ms / 1000.0
        self._next_at_s = float(at_s)
        self._seq = 0

    @property
    def poses(self) -> list[PoseSample]:
        """The recording's own pose stream (of the camera or the body: recording.pose_frame)."""
        return self.recording.pose_stream()

    def frame_at(self, at_s: float) -> CapturedFrame:
        return take_frame(self.recording, at_s, self.T_body_cam, self.max_skew_s)

    def grab(self, timeout_s: float = 2.0) -> CameraFrame:
        cap = self.frame_at(self._next_at_s)
        if cap.report["next_at_s"] is not None:      # the last frame repeats
            self._next_at_s = cap.report["next_at_s"]
        self._seq += 1
        return cap.camera_frame(self._seq, f"recording:{self.recording.path}")

    def close(self) -> None:
        self.recording.close()
