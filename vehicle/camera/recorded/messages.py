"""ROS message contents -> arrays, intrinsics and poses. Pure (fields in, numpy out): the bag readers
hand these the deserialized messages' fields, and tests call them on arrays.

Images follow sensor_msgs/Image (REP 118 for depth: 16UC1 is millimetres, 32FC1 metres, 0 or NaN
missing). Poses become PoseSamples of the body or the camera in the world (z up)."""
from __future__ import annotations

import numpy as np

from pipeline.geometry import CameraIntrinsics
from pipeline.pose_stream import PoseSample, matrix_to_quat, quat_to_matrix

from .errors import RecordingError

COLOUR_ENCODINGS = ("rgb8", "bgr8", "rgba8", "bgra8", "mono8", "8UC3", "8UC1")
DEPTH_ENCODINGS = {"16UC1": 1000.0, "mono16": 1000.0, "32FC1": None}   # PNG value per metre (None: float metres)

# PX4's VehicleOdometry (px4_msgs/msg/VehicleOdometry, PX4 v1.14+) for rosbags' typestore: a bag of a
# PX4 ROS 2 vehicle stores it without a definition the stock stores know.
PX4_VEHICLE_ODOMETRY_MSG = """\
uint64 timestamp
uint64 timestamp_sample
uint8 POSE_FRAME_UNKNOWN = 0
uint8 POSE_FRAME_NED = 1
uint8 POSE_FRAME_FRD = 2
uint8 pose_frame
float32[3] position
float32[4] q
uint8 VELOCITY_FRAME_UNKNOWN = 0
uint8 VELOCITY_FRAME_NED = 1
uint8 VELOCITY_FRAME_FRD = 2
uint8 VELOCITY_FRAME_BODY_FRD = 3
uint8 velocity_frame
float32[3] velocity
float32[3] angular_velocity
float32[3] position_variance
float32[3] orientation_variance
float32[3] velocity_variance
uint8 reset_counter
int8 quality
"""
PX4_VEHICLE_ODOMETRY = "px4_msgs/msg/VehicleOdometry"

_R_ENU_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
_R_FRD_FLU = np.diag([1.0, -1.0, -1.0])


def _pixels(data, height: int, width: int, step: int, channels: int, dtype, topic: str) -> np.ndarray:
    itemsize = np.dtype(dtype).itemsize
    buf = np.asarray(data, dtype=np.uint8).reshape(-1) if not isinstance(data, (bytes, bytearray, memoryview)) \
        else np.frombuffer(data, np.uint8)
    row = width * channels * itemsize
    if step < row or buf.size < step * height:
        raise RecordingError("truncated", f"{topic}: the image holds {buf.size} bytes, a {width}x{height} "
                                          f"image with step {step} needs {step * height}: the message is cut short")
    rows = buf[:step * height].reshape(height, step)[:, :row]
    return np.ascontiguousarray(rows).view(dtype).reshape(height, width, channels)


def colour_from_image(encoding: str, height: int, width: int, step: int, data, topic: str = "colour") -> np.ndarray:
    """sensor_msgs/Image -> uint8 HxWx3 RGB."""
    enc = encoding.strip()
    if enc not in COLOUR_ENCODINGS:
        raise RecordingError("unknown_encoding", f"{topic}: colour encoding {encoding!r} is not one of "
                                                 f"{', '.join(COLOUR_ENCODINGS)}")
    ch = 4 if enc in ("rgba8", "bgra8") else 3 if enc in ("rgb8", "bgr8", "8UC3") else 1
    px = _pixels(data, height, width, step, ch, np.uint8, topic)
    if ch == 1:
        return np.repeat(px, 3, axis=2)
    if enc.startswith("bgr") or enc == "8UC3":     # OpenCV's 8UC3 is BGR
        px = px[:, :, 2::-1]
    return np.ascontiguousarray(px[:, :, :3])


def depth_from_image(encoding: str, height: int, width: int, step: int, data, is_bigendian: bool = False,
                     topic: str = "depth") -> tuple[np.ndarray, float | None]:
    """sensor_msgs/Image depth -> (raw HxW array, PNG value per metre). 16UC1 stays uint16 millimetres
    (scale 1000, written unchanged); 32FC1 is float32 metres (scale None), NaN -> 0."""
    enc = encoding.strip()
    if enc not in DEPTH_ENCODINGS:
        raise RecordingError("unknown_encoding", f"{topic}: depth encoding {encoding!r} is not one of "
                                                 f"{', '.join(DEPTH_ENCODINGS)} (REP 118)")
    dt = np.dtype(np.uint16 if enc != "32FC1" else np.float32).newbyteorder(">" if is_bigendian else "<")
    px = _pixels(data, height, width, step, 1, dt, topic)[:, :, 0].astype(dt.newbyteorder("="))
    if enc == "32FC1":
        px = np.where(np.isfinite(px) & (px > 0), px, 0).astype(np.float32)
    return px, DEPTH_ENCODINGS[enc]


def colour_from_compressed(fmt: str, data, topic: str = "colour") -> np.ndarray:
    """sensor_msgs/CompressedImage (jpeg / png) -> uint8 HxWx3 RGB."""
    import cv2
    img = cv2.imdecode(np.frombuffer(bytes(data), np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        known = any(w in fmt.lower() for w in ("jpeg", "jpg", "png"))
        raise RecordingError("truncated" if known else "unknown_encoding",
                             f"{topic}: the compressed image (format {fmt!r}) does not decode"
                             + (": the message is cut short" if known else ": only jpeg and png are read"))
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def depth_from_compressed(fmt: str, data, topic: str = "depth") -> tuple[np.ndarray, float | None]:
    """compressed_depth_image_transport's "16UC1; compressedDepth png" (a 12-byte header, then a
    16-bit PNG) or a plain 16-bit PNG -> (uint16 millimetres, 1000)."""
    import cv2
    raw = bytes(data)
    if "compressedDepth" in fmt:
        if not fmt.startswith("16UC1"):
            raise RecordingError("unknown_encoding", f"{topic}: compressed depth {fmt!r}: only 16UC1 is read")
        raw = raw[12:]
    img = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None or img.dtype != np.uint16 or img.ndim != 2:
        raise RecordingError("unknown_encoding", f"{topic}: compressed depth {fmt!r} is not a 16-bit PNG")
    return img, 1000.0


def intrinsics_from_camera_info(width: int, height: int, k, topic: str = "camera_info") -> CameraIntrinsics:
    """sensor_msgs/CameraInfo's K (row-major 3x3) -> pinhole intrinsics. Distortion is not applied:
    the images are taken as rectified (record image_rect topics)."""
    K = np.asarray(k, float).reshape(-1)
    if K.size != 9 or not K[0] > 0 or not K[4] > 0:
        raise RecordingError("no_camera_info", f"{topic}: K is {K.tolist()}: an uncalibrated camera "
                                               "(record the calibrated camera_info or pass --intrinsics FILE)")
    return CameraIntrinsics(float(K[0]), float(K[4]), float(K[2]), float(K[5]), int(width), int(height))


def pose_sample(t_s: float, p, q_wxyz, reset_counter: int = 0) -> PoseSample:
    return PoseSample(float(t_s), np.asarray(p, float), np.asarray(q_wxyz, float) / np.linalg.norm(q_wxyz),
                      int(reset_counter))


def ros_pose_sample(t_s: float, position, orientation_xyzw) -> PoseSample:
    """geometry_msgs Pose / Transform (x, y, z; quaternion x, y, z, w - scalar last) -> PoseSample."""
    x, y, z, w = (float(v) for v in orientation_xyzw)
    return pose_sample(t_s, position, (w, x, y, z))


def px4_odometry_sample(t_sample_us: int, position_ned, q_ned_frd_wxyz, reset_counter: int,
                        T_world_home: np.ndarray | None = None) -> PoseSample:
    """px4_msgs/VehicleOdometry (body FRD in local NED, timestamp_sample in microseconds) -> the body
    (FLU) in the world (z up), home placed by the profile's [frame]."""
    T_wh = np.eye(4) if T_world_home is None else np.asarray(T_world_home, float)
    p_home = _R_ENU_NED @ np.asarray(position_ned, float)
    p_world = T_wh[:3, :3] @ p_home + T_wh[:3, 3]
    R = T_wh[:3, :3] @ _R_ENU_NED @ quat_to_matrix(q_ned_frd_wxyz) @ _R_FRD_FLU
    return PoseSample(t_sample_us * 1e-6, p_world, matrix_to_quat(R), int(reset_counter))
