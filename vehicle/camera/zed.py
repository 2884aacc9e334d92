"""Stereolabs ZED through the ZED SDK's pyzed (installed with the SDK's own installer, not from
PyPI: it is not installable here, so this is written against the SDK's documented API and its test
is skipped with that reason). Depth is the SDK's metric depth of the left camera, registered to the
left image; the timestamp is the image's (TIME_REFERENCE.IMAGE), on the host clock."""
from __future__ import annotations

import numpy as np

from pipeline.geometry import CameraIntrinsics

from .base import CameraError, CameraFrame


class ZedCamera:
    name = "zed"

    def __init__(self, serial: int | None = None, fps: int = 30):
        try:
            import pyzed.sl as sl
        except ImportError:
            raise CameraError("zed: the ZED SDK's Python API (pyzed) is not installed: install the ZED SDK and run "
                              "its get_python_api.py") from None
        self._sl = sl
        init = sl.InitParameters(camera_resolution=sl.RESOLUTION.VGA, camera_fps=fps, depth_mode=sl.DEPTH_MODE.NEURAL,
                                 coordinate_units=sl.UNIT.METER)
        if serial is not None:
            init.set_from_serial_number(int(serial))
        self._cam = sl.Camera()
        err = self._cam.open(init)
        if err != sl.ERROR_CODE.SUCCESS:
            raise CameraError(f"zed: cannot open the camera ({err})")
        c = self._cam.get_camera_information().camera_configuration.calibration_parameters.left_cam
        self.intrinsics = CameraIntrinsics(c.fx, c.fy, c.cx, c.cy, c.image_size.width, c.image_size.height)
        self._img, self._depth, self._seq = sl.Mat(), sl.Mat(), 0

    def grab(self, timeout_s: float = 2.0) -> CameraFrame:
        sl = self._sl
        if self._cam.grab() != sl.ERROR_CODE.SUCCESS:
            raise CameraError("zed: grab failed")
        self._cam.retrieve_image(self._img, sl.VIEW.LEFT)
        self._cam.retrieve_measure(self._depth, sl.MEASURE.DEPTH)
        t_s = self._cam.get_timestamp(sl.TIME_REFERENCE.IMAGE).get_nanoseconds() * 1e-9
        bgra = self._img.get_data()
        depth = np.nan_to_num(self._depth.get_data().astype(np.float32), nan=0.0, posinf=0.0, neginf=0.0)
        self._seq += 1
        return CameraFrame(np.ascontiguousarray(bgra[:, :, 2::-1]), depth, self.intrinsics, t_s, self._seq, "zed")

    def close(self) -> None:
        self._cam.close()
