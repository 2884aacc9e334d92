"""The console's camera: the source the vehicle profile names (the demo: the simulated vehicle's,
on the port from its `camera` event), the vehicle link's pose buffer, and what the routes ask of
them - a status, a low-rate JPEG preview (rendered on demand, cached by age) and captures placed
with the vehicle's own pose stream (vehicle/camera/scene.py). Blocking calls: use them off the
event loop."""
from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np

from .domain_errors import CameraUnreachable, NoCamera, PoseRefused

PREVIEW_MAX_AGE_S = 0.5      # a preview this fresh is served again: two pollers cost one render
PREVIEW_WIDTH_PX = 320
GAP_FACTOR = 2.5             # a bracket this many times the stream's usual interval: poses were dropped


def _interval_s(poses) -> float:
    """The pose stream's usual sample interval (the median; 20 ms at the sim's 50 Hz)."""
    t = np.array([p.t_s for p in poses[-50:]])
    return float(np.median(np.diff(t))) if len(t) > 2 else np.inf


class ConsoleCamera:
    def __init__(self, profile, poses, options: dict[str, Any] | None = None):
        cam = None if profile is None else profile.camera
        self.camera_id: str | None = None if cam is None else cam.id
        self.T_body_cam: np.ndarray | None = None if cam is None else cam.T()
        self.poses = poses
        self.options = dict(options or {})   # the source's options (the sim's port)
        self._source = None
        self._lock = threading.Lock()        # one request at a time on the source's link
        self._preview: tuple[float, bytes] | None = None
        self.last_error: str | None = None
        self.n_frames = 0
        self.last_frame_t_s: float | None = None

    @property
    def configured(self) -> bool:
        return self.camera_id is not None

    def attach(self, **options: Any) -> None:
        """The source's options (the sim's port once its `camera` event is read); reopens."""
        with self._lock:
            self.options.update(options)
            self._close()

    def _open(self):
        from pipeline import registry

        from vehicle.camera import registry as cam_registry  # noqa: F401 - registers the sources
        from vehicle.camera.base import CameraError
        if self._source is None:
            try:
                self._source = registry.create("camera", self.camera_id, **self.options)
            except CameraError as e:
                raise CameraUnreachable(str(e)) from None
            except Exception as e:  # noqa: BLE001 - unknown id or options: the profile's to fix
                raise CameraUnreachable(f"camera {self.camera_id!r} from the vehicle profile cannot be opened: {e}") from None
        return self._source

    def _close(self) -> None:
        if self._source is not None:
            try:
                self._source.close()
            except Exception:  # noqa: BLE001
                pass
            self._source = None

    def grab(self, timeout_s: float = 2.0):
        """A frame now (CameraFrame); the link is reopened once if it broke."""
        from vehicle.camera.base import CameraError
        if not self.configured:
            raise NoCamera("the vehicle profile names no camera ([camera] with id and T_body_cam): "
                           "capture needs one; upload a scene instead")
        with self._lock:
            for attempt in (0, 1):
                try:
                    frame = self._open().grab(timeout_s)
                    self.n_frames += 1
                    self.last_frame_t_s, self.last_error = frame.t_s, None
                    return frame
                except CameraError as e:
                    self._close()
                    self.last_error = str(e)
                    if attempt:
                        raise CameraUnreachable(f"the camera gave no frame: {e}") from None
                except CameraUnreachable as e:
                    self.last_error = e.detail
                    raise

    def capture(self, name: str = "capture", max_pose_age_s: float | None = None, tries: int = 3):
        """(CameraFrame, CapturedScene): a frame placed with the vehicle's pose stream. A frame that
        fell into a gap of the stream (poses dropped on a loaded host: a tilting vehicle's attitude
        is then interpolated over too long) is taken again, up to `tries` frames."""
        from pipeline.pose_stream import PoseLookupError
        from vehicle.camera.scene import DEFAULT_MAX_POSE_AGE_S, frame_to_scene
        for attempt in range(tries):
            frame = self.grab()
            poses = self.poses.wait_covering(frame.t_s, 0.3)   # a pose usually follows the image by a few ms
            try:
                cap = frame_to_scene(frame, poses, self.T_body_cam, max_pose_age_s or DEFAULT_MAX_POSE_AGE_S, name)
            except PoseLookupError as e:
                raise PoseRefused(e.reason, f"the frame cannot be placed: {e}") from None
            if cap.lookup.t_after_s - cap.lookup.t_before_s <= GAP_FACTOR * _interval_s(poses):
                break
        return frame, cap

    def wait_still(self, timeout_s: float = 4.0, window_s: float = 0.4, max_move_m: float = 0.004,
                   max_turn_deg: float = 0.15) -> bool:
        """Until the vehicle's own poses over the last `window_s` stay within a few mm and a tenth of
        a degree (a check capture after a move: no tilt from braking left in it); False at the timeout."""
        from pipeline.pose_stream import rotation_angle_deg
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            s = self.poses.samples()
            if s and s[-1].t_s - s[0].t_s >= window_s:
                recent = [x for x in s if x.t_s >= s[-1].t_s - window_s]
                p = np.array([x.p_world for x in recent])
                R0 = recent[-1].T_world_body()[:3, :3]
                if (np.ptp(p, axis=0).max() <= max_move_m and
                        max(rotation_angle_deg(R0, x.T_world_body()[:3, :3]) for x in recent) <= max_turn_deg):
                    return True
            time.sleep(0.05)
        return False

    def preview_jpeg(self, max_age_s: float = PREVIEW_MAX_AGE_S) -> bytes:
        import cv2
        now = time.monotonic()
        cached = self._preview
        if cached is not None and now - cached[0] <= max_age_s:
            return cached[1]
        frame = self.grab()
        h, w = frame.color.shape[:2]
        small = cv2.resize(frame.color, (PREVIEW_WIDTH_PX, round(h * PREVIEW_WIDTH_PX / w)), interpolation=cv2.INTER_AREA)
        ok, buf = cv2.imencode(".jpg", cv2.cvtColor(small, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 75])
        self._preview = (time.monotonic(), buf.tobytes())
        return self._preview[1]

    def status(self) -> dict[str, Any]:
        samples = self.poses.samples() if self.poses is not None else []
        return {"configured": self.configured, "id": self.camera_id,
                "connected": self._source is not None, "last_error": self.last_error, "frames": self.n_frames,
                "T_body_cam": None if self.T_body_cam is None else np.round(self.T_body_cam, 7).tolist(),
                "pose_samples": len(samples), "pose_t_s": samples[-1].t_s if samples else None,
                "preview": "/api/v1/camera/preview.jpg" if self.configured else None}

    def close(self) -> None:
        with self._lock:
            self._close()
