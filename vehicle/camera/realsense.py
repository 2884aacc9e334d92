"""Intel RealSense through pyrealsense2: colour (rgb8) and depth (z16) streams, depth aligned to
colour by the SDK (rs.align), intrinsics and depth scale from the device, the frame's timestamp.

The timestamp is the SDK's global time (the device clock mapped onto this host's clock, ms); the
pose stream must be on that clock too (vehicle/camera/scene.py looks the pose up at it). The
conversions are pure functions on arrays (tested without a device); RealSenseCamera is the I/O."""
from __future__ import annotations

import numpy as np

from pipeline.geometry import CameraIntrinsics

from .base import CameraError, CameraFrame


def depth_z16_to_m(z16: np.ndarray, depth_scale_m: float) -> np.ndarray:
    """A z16 depth image (device units; metres = value x depth_scale, 0 = no reading) -> float32 metres."""
    if z16.dtype != np.uint16 or z16.ndim != 2:
        raise CameraError(f"realsense: depth must be uint16 HxW (z16), got {z16.dtype} {z16.shape}")
    if not depth_scale_m > 0:
        raise CameraError(f"realsense: the device reports depth scale {depth_scale_m}: not a metric depth stream")
    return z16.astype(np.float32) * np.float32(depth_scale_m)


def rs_intrinsics(width: int, height: int, fx: float, fy: float, ppx: float, ppy: float) -> CameraIntrinsics:
    """rs.intrinsics of the colour stream (which aligned depth shares) -> pinhole intrinsics."""
    return CameraIntrinsics(float(fx), float(fy), float(ppx), float(ppy), int(width), int(height))


def colour_to_rgb(pixels: np.ndarray, fmt: str) -> np.ndarray:
    """The colour stream's HxWx3 pixels in format `rgb8` / `bgr8` -> uint8 RGB."""
    if pixels.dtype != np.uint8 or pixels.ndim != 3 or pixels.shape[2] != 3:
        raise CameraError(f"realsense: colour must be uint8 HxWx3, got {pixels.dtype} {pixels.shape}")
    if fmt == "rgb8":
        return np.ascontiguousarray(pixels)
    if fmt == "bgr8":
        return np.ascontiguousarray(pixels[:, :, ::-1])
    raise CameraError(f"realsense: colour format {fmt!r} is not rgb8 or bgr8")


def frame_time_s(timestamp_ms: float) -> float:
    return float(timestamp_ms) / 1000.0


def to_camera_frame(colour: np.ndarray, fmt: str, z16: np.ndarray, depth_scale_m: float, intr: CameraIntrinsics,
                    timestamp_ms: float, seq: int, serial: str) -> CameraFrame:
    return CameraFrame(colour_to_rgb(colour, fmt), depth_z16_to_m(z16, depth_scale_m), intr, frame_time_s(timestamp_ms),
                       seq, f"realsense:{serial}", meta={"depth_scale_m": float(depth_scale_m)})


class RealSenseCamera:
    name = "realsense"

    def __init__(self, serial: str | None = None, width: int = 640, height: int = 480, fps: int = 30):
        try:
            import pyrealsense2 as rs
        except ImportError:
            raise CameraError("realsense: pyrealsense2 is not installed (pip install 'aermani-place[realsense]')") from None
        devices = [d.get_info(rs.camera_info.serial_number) for d in rs.context().query_devices()]
        if not devices:
            raise CameraError("realsense: no RealSense device is connected (pyrealsense2 sees none): plug it into "
                              "a USB 3 port, or check `rs-enumerate-devices`")
        if serial is not None and serial not in devices:
            raise CameraError(f"realsense: no device with serial {serial} (connected: {', '.join(devices)})")
        self.serial = serial or devices[0]
        self._rs = rs
        cfg = rs.config()
        cfg.enable_device(self.serial)
        cfg.enable_stream(rs.stream.depth, width, height, rs.format.z16, fps)
        cfg.enable_stream(rs.stream.color, width, height, rs.format.rgb8, fps)
        self._pipe = rs.pipeline()
        try:
            prof = self._pipe.start(cfg)
        except RuntimeError as e:
            raise CameraError(f"realsense {self.serial}: cannot start {width}x{height}@{fps} colour + depth ({e})") from None
        sensor = prof.get_device().first_depth_sensor()
        if sensor.supports(rs.option.global_time_enabled):
            sensor.set_option(rs.option.global_time_enabled, 1)
        self.depth_scale_m = float(sensor.get_depth_scale())
        self._align = rs.align(rs.stream.color)
        i = prof.get_stream(rs.stream.color).as_video_stream_profile().get_intrinsics()
        self.intrinsics = rs_intrinsics(i.width, i.height, i.fx, i.fy, i.ppx, i.ppy)
        self._seq = 0

    def grab(self, timeout_s: float = 2.0) -> CameraFrame:
        try:
            frames = self._align.process(self._pipe.wait_for_frames(int(timeout_s * 1000)))
        except RuntimeError as e:
            raise CameraError(f"realsense {self.serial}: no frame within {timeout_s:.1f} s ({e})") from None
        c, d = frames.get_color_frame(), frames.get_depth_frame()
        if not c or not d:
            raise CameraError(f"realsense {self.serial}: a frame set without colour or depth")
        self._seq += 1
        return to_camera_frame(np.asanyarray(c.get_data()), "rgb8", np.asanyarray(d.get_data()), self.depth_scale_m,
                               self.intrinsics, c.get_timestamp(), self._seq, self.serial)

    def close(self) -> None:
        self._pipe.stop()
