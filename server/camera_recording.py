"""The console's camera when it plays a recording (`serve --camera-recording PATH`): a bag, MCAP or
TUM folder read through vehicle/camera/recorded, scrubbed by time. Every frame is placed with the
recording's own poses (its T_world_cam at the frame's stamp, or its body pose x the profile's
T_body_cam), never the vehicle's: the vehicle that flew it is not the one connected now.

Same face as server/camera.py's ConsoleCamera for the routes (status, preview_jpeg, capture), plus
the time: `at_s`, seconds after the recording's first colour frame, as `aermani-place capture --at`.
Blocking calls: use them off the event loop."""
from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.geometry import RGBDFrame

from .domain_errors import CameraUnreachable, InvalidInput

PREVIEW_WIDTH_PX = 320
PREVIEW_CACHE = 32           # previews kept by frame: scrubbing back and forth decodes each frame once
AT_SLACK_S = 0.05            # as match_frame: stamps rounded by a writer still land


class OutsideRecording(InvalidInput):
    """A time before the recording's first colour frame or after its last."""
    code = "outside_recording"


class RecordingRefused(InvalidInput):
    """The recording cannot give the frame at that time (skew, pose stream ended); `code` is the
    recording's reason (vehicle/camera/recorded/errors.py)."""

    def __init__(self, reason: str, detail: str):
        super().__init__(detail, field="at_s")
        self.code = reason


@dataclass(frozen=True, eq=False)
class RecordedCapture:
    """What store_capture reads of a capture (as vehicle.camera.scene.CapturedScene), from a recording."""
    frame: RGBDFrame
    t_s: float                       # the colour frame's stamp on the recording's clock
    T_world_body: np.ndarray | None  # None: the recording gives the camera's own pose
    lookup: None
    source: str
    at_s: float
    report: dict


class RecordingCamera:
    is_recording = True
    camera_id = "recording"

    def __init__(self, path: str | Path, intrinsics: str | Path | None = None, profile=None):
        from vehicle.camera.recorded import open_recording
        from vehicle.camera.recorded.errors import RecordingError
        T_wh = None
        self.T_body_cam = None if profile is None or profile.camera is None else profile.camera.T()
        if profile is not None:
            from vehicle import frames
            T_wh = frames.home_pose(profile.frame.home_world_m, profile.frame.home_yaw_deg)
        self.path = str(path)
        try:
            self.recording = open_recording(path, intrinsics=intrinsics, T_world_home=T_wh)
        except RecordingError as e:   # refused before the console starts, naming what is missing
            raise CameraUnreachable(f"--camera-recording {path}: {e}") from None
        rec = self.recording
        self.t_first_s = float(rec.colour_times_s[0] if rec.t_first_s is None else rec.t_first_s)
        t_last = float(rec.colour_times_s[-1] if rec.t_last_s is None else rec.t_last_s)
        self.duration_s = max(0.0, t_last - self.t_first_s)
        self.at_s = 0.0                      # the time last previewed or captured: the page's slider
        self._lock = threading.Lock()        # one reader of the recording at a time
        self._previews: OrderedDict[float, bytes] = OrderedDict()   # frame stamp -> JPEG
        self.last_error: str | None = None
        self.n_frames = 0
        self.poses = None

    configured = True

    def attach(self, **options: Any) -> None:
        """A live source's options (the sim's port): nothing to a recording."""

    def _check(self, at_s: float | None) -> float:
        at = self.at_s if at_s is None else float(at_s)
        if not (-AT_SLACK_S <= at <= self.duration_s + AT_SLACK_S) or not np.isfinite(at):
            raise OutsideRecording(f"at_s {at:g} s is outside the recording: its colour frames run from 0 to "
                                   f"{self.duration_s:.3f} s after the first; pick a time in that range",
                                   field="at_s")
        return min(max(at, 0.0), self.duration_s)

    def frame_at(self, at_s: float | None = None):
        """The recording's CapturedFrame nearest at_s (default: the current time); its time becomes the current one."""
        from vehicle.camera.recorded import take_frame
        from vehicle.camera.recorded.errors import RecordingError
        at = self._check(at_s)
        with self._lock:
            try:
                cap = take_frame(self.recording, at, self.T_body_cam)
            except RecordingError as e:
                self.last_error = str(e)
                if e.reason in ("no_colour", "no_depth", "skew", "pose_ends", "no_pose", "no_extrinsics", "size_mismatch"):
                    raise RecordingRefused(e.reason, f"the recording's frame at {at:.3f} s cannot be taken: {e}") from None
                raise CameraUnreachable(f"the recording gave no frame at {at:.3f} s: {e}") from None
            self.at_s, self.last_error = float(cap.report["at_s"]), None   # the frame's own time
            self.n_frames += 1
        return cap

    def capture(self, name: str = "capture", at_s: float | None = None, **_: Any):
        """(CapturedFrame, RecordedCapture) at at_s: the frame with the recording's pose."""
        cap = self.frame_at(at_s)
        T_wb = None
        if cap.report.get("pose_frame") == "body" and self.T_body_cam is not None:
            T_wb = cap.T_world_cam @ np.linalg.inv(self.T_body_cam)
        rgbd = RGBDFrame(cap.color, cap.depth_m, cap.intrinsics, cap.T_world_cam, name=name)
        return cap, RecordedCapture(rgbd, cap.t_s, T_wb, None, f"recording:{self.path}", float(cap.report["at_s"]),
                                    cap.report)

    def preview_jpeg(self, at_s: float | None = None) -> bytes:
        return self.preview_at(at_s)[0]

    def preview_at(self, at_s: float | None = None) -> tuple[bytes, float]:
        """(JPEG, the frame's own time in s after the first): the page shows which frame it got."""
        import cv2
        cap = self.frame_at(at_s)
        at = float(cap.report["at_s"])
        hit = self._previews.get(cap.t_s)
        if hit is not None:
            self._previews.move_to_end(cap.t_s)
            return hit, at
        h, w = cap.color.shape[:2]
        small = cv2.resize(cap.color, (PREVIEW_WIDTH_PX, round(h * PREVIEW_WIDTH_PX / w)), interpolation=cv2.INTER_AREA)
        ok, buf = cv2.imencode(".jpg", cv2.cvtColor(small, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 75])
        self._previews[cap.t_s] = buf.tobytes()
        while len(self._previews) > PREVIEW_CACHE:
            self._previews.popitem(last=False)
        return self._previews[cap.t_s], at

    def scene_meta(self, cap: RecordedCapture) -> dict[str, Any]:
        """What the stored scene says of its source and time (console.json)."""
        r = cap.report
        return {"recording": {"path": self.path, "kind": self.recording.kind, "at_s": round(cap.at_s, 6),
                              "t_s": cap.t_s, "pose_frame": r.get("pose_frame"), "skew_ms": r.get("skew_ms"),
                              "topics": r.get("topics")}}

    def status(self) -> dict[str, Any]:
        return {"configured": True, "id": self.camera_id, "connected": True, "last_error": self.last_error,
                "frames": self.n_frames,
                "T_body_cam": None if self.T_body_cam is None else np.round(self.T_body_cam, 7).tolist(),
                "pose_samples": 0, "pose_t_s": None, "preview": "/api/v1/camera/preview.jpg",
                "source": "recording", "recording": self.path, "recording_kind": self.recording.kind,
                "duration_s": round(self.duration_s, 6), "at_s": round(self.at_s, 6)}

    def close(self) -> None:
        with self._lock:
            try:
                self.recording.close()
            except Exception:  # noqa: BLE001 - closing at shutdown: nothing to tell anyone
                pass
