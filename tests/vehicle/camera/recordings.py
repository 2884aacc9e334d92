"""Writes real recordings for the tests and the benchmark: ROS 1 bags, ROS 2 bags (sqlite3 / mcap),
bare MCAP files (the mcap writer, ROS 2 schemas) and TUM folders, from the real RGB-D frames of
../shared/data/rgbd-real, a known moving trajectory and jittered stamps. `Flaws` breaks one thing
at a time (the bad-recording tests)."""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from pipeline.pose_stream import matrix_to_quat

# the lab example's camera: looking down, image top to the nose (vehicle/profiles/lab-mocap.example.toml)
T_BODY_CAM = np.array([[0.0, -1.0, 0.0, 0.08], [-1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, -0.05], [0, 0, 0, 1.0]])
COLOUR_FRAME, DEPTH_FRAME, BODY_FRAME = "camera_color_optical_frame", "camera_depth_optical_frame", "base_link"


def T_world_body(t: float) -> np.ndarray:
    """A body circling at 0.25 m/s, climbing, yawing and rocking: nothing in it is constant."""
    w = 0.5
    p = [0.5 * np.cos(w * t), 0.5 * np.sin(w * t), 1.2 + 0.1 * t]
    yaw, roll, pitch = w * t + 0.3, 0.05 * np.sin(2 * t), 0.04 * np.cos(1.5 * t)
    cy, sy, cr, sr, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
    R = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]]) @ np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]]) \
        @ np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def T_world_cam(t: float) -> np.ndarray:
    return T_world_body(t) @ T_BODY_CAM


@dataclass
class Flaws:
    no_depth: bool = False
    no_info: bool = False
    depth_half_size: bool = False        # depth 320x240 and no depth camera info
    pose_ends_early: bool = False        # the pose stream stops before the last frames
    skew_s: float = 0.0                  # added to every depth stamp
    colour_encoding: str = "rgb8"        # "yuv422" = an unknown one
    depth_encoding: str = "16UC1"        # or "32FC1"
    colour_compressed: str | None = None # "png" / "jpeg": sensor_msgs/CompressedImage colour
    depth_compressed: bool = False       # compressed_depth_image_transport's "16UC1; compressedDepth png"


@dataclass
class Scene:
    colours: list[np.ndarray]
    depths_raw: list[np.ndarray]         # uint16 at depth_scale
    depth_scale: float
    intrinsics: dict
    t0: float = 1700000000.0
    colour_t: list[float] = field(default_factory=list)
    depth_t: list[float] = field(default_factory=list)
    pose_t: list[float] = field(default_factory=list)

    def depth_m(self, i: int) -> np.ndarray:
        return self.depths_raw[i].astype(np.float32) / np.float32(self.depth_scale)

    def depth_mm(self, i: int) -> np.ndarray:
        return np.round(self.depths_raw[i].astype(np.float64) * 1000.0 / self.depth_scale).astype(np.uint16)


def real_scene(rgbd_real: Path, folder: str = "ycb-video-posecnn", n: int = 6, seed: int = 0) -> Scene:
    meta = json.loads((rgbd_real / folder / "intrinsics.json").read_text())
    cs = sorted((rgbd_real / folder / "color").glob("*.png"))
    ds = sorted((rgbd_real / folder / "depth").glob("*.png"))
    colours = [cv2.cvtColor(cv2.imread(str(p)), cv2.COLOR_BGR2RGB) for p in cs]
    depths = [cv2.imread(str(p), cv2.IMREAD_UNCHANGED) for p in ds]
    rng = np.random.default_rng(seed)
    sc = Scene([colours[i % len(colours)] for i in range(n)], [depths[i % len(depths)] for i in range(n)],
               float(meta["depth_scale"]), {k: meta[k] for k in ("fx", "fy", "cx", "cy", "width", "height")})
    # 30 Hz colour +-3 ms, depth within 8 ms of it, poses at 100 Hz +-2 ms from before to after
    sc.colour_t = [sc.t0 + 0.2 + i / 30.0 + rng.uniform(-0.003, 0.003) for i in range(n)]
    sc.depth_t = [t + rng.uniform(-0.008, 0.008) for t in sc.colour_t]
    sc.pose_t = [sc.t0 + k / 100.0 + rng.uniform(-0.002, 0.002) for k in range(int((n / 30.0 + 0.4) * 100))]
    return sc


# ---------------------------------------------------------------------------------------------
def _stamp(ts, t: float):
    Time = ts.types["builtin_interfaces/msg/Time"]
    sec = int(np.floor(t))
    return Time(sec=sec, nanosec=int(round((t - sec) * 1e9)))


def _header(ts, t: float, frame: str, ros1: bool):
    H = ts.types["std_msgs/msg/Header"]
    return H(seq=0, stamp=_stamp(ts, t), frame_id=frame) if ros1 else H(stamp=_stamp(ts, t), frame_id=frame)


def _image(ts, t, frame, arr: np.ndarray, encoding: str, ros1: bool):
    Image = ts.types["sensor_msgs/msg/Image"]
    h, w = arr.shape[:2]
    data = np.ascontiguousarray(arr).view(np.uint8).reshape(-1)
    return Image(header=_header(ts, t, frame, ros1), height=h, width=w, encoding=encoding, is_bigendian=0,
                 step=data.size // h, data=data)


def _info(ts, t, frame, intr: dict, ros1: bool, w: int | None = None, h: int | None = None):
    CI, ROI = ts.types["sensor_msgs/msg/CameraInfo"], ts.types["sensor_msgs/msg/RegionOfInterest"]
    K = np.array([intr["fx"], 0, intr["cx"], 0, intr["fy"], intr["cy"], 0, 0, 1.0])
    P = np.array([intr["fx"], 0, intr["cx"], 0, 0, intr["fy"], intr["cy"], 0, 0, 0, 1.0, 0])
    roi = ROI(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    kw = dict(header=_header(ts, t, frame, ros1), height=h or intr["height"], width=w or intr["width"],
              distortion_model="plumb_bob", binning_x=0, binning_y=0, roi=roi)
    if ros1:
        return CI(D=np.zeros(5), K=K, R=np.eye(3).reshape(-1), P=P, **kw)
    return CI(d=np.zeros(5), k=K, r=np.eye(3).reshape(-1), p=P, **kw)


def _pose_parts(ts, T: np.ndarray):
    P, Q = ts.types["geometry_msgs/msg/Point"], ts.types["geometry_msgs/msg/Quaternion"]
    w, x, y, z = matrix_to_quat(T[:3, :3])
    return P(x=T[0, 3], y=T[1, 3], z=T[2, 3]), Q(x=x, y=y, z=z, w=w)


def _transform(ts, t, parent, child, T, ros1):
    V, Q = ts.types["geometry_msgs/msg/Vector3"], ts.types["geometry_msgs/msg/Quaternion"]
    TS, Tr = ts.types["geometry_msgs/msg/TransformStamped"], ts.types["geometry_msgs/msg/Transform"]
    w, x, y, z = matrix_to_quat(T[:3, :3])
    return TS(header=_header(ts, t, parent, ros1), child_frame_id=child,
              transform=Tr(translation=V(x=T[0, 3], y=T[1, 3], z=T[2, 3]), rotation=Q(x=x, y=y, z=z, w=w)))


def pose_msg(ts, kind: str, t: float, ros1: bool):
    """One pose message of `kind`: odom_camera (child = the colour frame), pose_body (PoseStamped of
    the body), tf_camera (TF world -> colour frame), px4 (VehicleOdometry of the body, NED/FRD)."""
    if kind == "odom_camera":
        O, PWC, TWC = (ts.types[k] for k in ("nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseWithCovariance",
                                             "geometry_msgs/msg/TwistWithCovariance"))
        Pose, Tw, V = ts.types["geometry_msgs/msg/Pose"], ts.types["geometry_msgs/msg/Twist"], \
            ts.types["geometry_msgs/msg/Vector3"]
        p, q = _pose_parts(ts, T_world_cam(t - 1700000000.0))
        zero = V(x=0.0, y=0.0, z=0.0)
        return "nav_msgs/msg/Odometry", O(header=_header(ts, t, "world", ros1), child_frame_id=COLOUR_FRAME,
                                          pose=PWC(pose=Pose(position=p, orientation=q), covariance=np.zeros(36)),
                                          twist=TWC(twist=Tw(linear=zero, angular=zero), covariance=np.zeros(36)))
    if kind == "pose_body":
        PS, Pose = ts.types["geometry_msgs/msg/PoseStamped"], ts.types["geometry_msgs/msg/Pose"]
        p, q = _pose_parts(ts, T_world_body(t - 1700000000.0))
        return "geometry_msgs/msg/PoseStamped", PS(header=_header(ts, t, "world", ros1),
                                                   pose=Pose(position=p, orientation=q))
    if kind == "tf_camera":
        TF = ts.types["tf2_msgs/msg/TFMessage"]
        return "tf2_msgs/msg/TFMessage", TF(transforms=[_transform(ts, t, "world", COLOUR_FRAME,
                                                                   T_world_cam(t - 1700000000.0), ros1)])
    assert kind == "px4"
    VO = ts.types["px4_msgs/msg/VehicleOdometry"]
    T = T_world_body(t - 1700000000.0)
    R_enu_ned = np.array([[0.0, 1, 0], [1, 0, 0], [0, 0, -1]])
    R_ned_frd = R_enu_ned @ T[:3, :3] @ np.diag([1.0, -1, -1])
    us = int(round(t * 1e6))
    f3 = np.zeros(3, np.float32)
    return "px4_msgs/msg/VehicleOdometry", VO(
        timestamp=us, timestamp_sample=us, pose_frame=1, position=(R_enu_ned @ T[:3, 3]).astype(np.float32),
        q=matrix_to_quat(R_ned_frd).astype(np.float32), velocity_frame=1, velocity=f3, angular_velocity=f3,
        position_variance=f3, orientation_variance=f3, velocity_variance=f3, reset_counter=0, quality=0)


def messages(ts, sc: Scene, pose_kind: str, fl: Flaws, ros1: bool):
    """(topic, msgtype, t_s, msg) in time order."""
    out = []
    enc = fl.colour_encoding
    for i, t in enumerate(sc.colour_t):
        if fl.colour_compressed:
            CI = ts.types["sensor_msgs/msg/CompressedImage"]
            ok, buf = cv2.imencode("." + fl.colour_compressed, cv2.cvtColor(sc.colours[i], cv2.COLOR_RGB2BGR))
            out.append(("/camera/color/image_raw/compressed", "sensor_msgs/msg/CompressedImage", t,
                        CI(header=_header(ts, t, COLOUR_FRAME, ros1), format=f"rgb8; {fl.colour_compressed} compressed bgr8",
                           data=buf.reshape(-1))))
        else:
            out.append(("/camera/color/image_raw", "sensor_msgs/msg/Image", t,
                        _image(ts, t, COLOUR_FRAME, sc.colours[i], enc, ros1)))
        if not fl.no_info:
            out.append(("/camera/color/camera_info", "sensor_msgs/msg/CameraInfo", t,
                        _info(ts, t, COLOUR_FRAME, sc.intrinsics, ros1)))
    if not fl.no_depth:
        for i, t in enumerate(sc.depth_t):
            t = t + fl.skew_s
            d = sc.depth_mm(i) if fl.depth_encoding == "16UC1" else sc.depth_m(i)
            if fl.depth_half_size:
                d = cv2.resize(d, (d.shape[1] // 2, d.shape[0] // 2), interpolation=cv2.INTER_NEAREST)
            if fl.depth_compressed:   # its 12-byte ConfigHeader (format, depthParam[2]), then the PNG
                CI = ts.types["sensor_msgs/msg/CompressedImage"]
                png = cv2.imencode(".png", d)[1].reshape(-1)
                out.append(("/camera/aligned_depth_to_color/image_raw/compressedDepth", "sensor_msgs/msg/CompressedImage",
                            t, CI(header=_header(ts, t, COLOUR_FRAME, ros1), format="16UC1; compressedDepth png",
                                  data=np.concatenate([np.zeros(12, np.uint8), png]))))
                continue
            out.append(("/camera/aligned_depth_to_color/image_raw", "sensor_msgs/msg/Image", t,
                        _image(ts, t, COLOUR_FRAME, d, fl.depth_encoding, ros1)))
    pose_t = sc.pose_t if not fl.pose_ends_early else [t for t in sc.pose_t if t < sc.colour_t[-2]]
    topic = {"odom_camera": "/camera/odom", "pose_body": "/vehicle/pose", "tf_camera": "/tf",
             "px4": "/fmu/out/vehicle_odometry"}[pose_kind]
    for t in pose_t:
        mtype, m = pose_msg(ts, pose_kind, t, ros1)
        out.append((topic, mtype, t, m))
    return sorted(out, key=lambda r: r[2])


def typestore(ros1: bool):
    from rosbags.typesys import Stores, get_typestore
    from rosbags.typesys.msg import get_types_from_msg
    from vehicle.camera.recorded.messages import PX4_VEHICLE_ODOMETRY, PX4_VEHICLE_ODOMETRY_MSG
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if not ros1:
        ts.register(get_types_from_msg(PX4_VEHICLE_ODOMETRY_MSG, PX4_VEHICLE_ODOMETRY))
    return ts


def write_ros1(path: Path, sc: Scene, pose_kind: str = "odom_camera", fl: Flaws = Flaws()) -> Path:
    from rosbags.rosbag1 import Writer
    ts = typestore(True)
    conns = {}
    with Writer(path) as w:
        for topic, mtype, t, m in messages(ts, sc, pose_kind, fl, True):
            if topic not in conns:
                conns[topic] = w.add_connection(topic, mtype, typestore=ts)
            w.write(conns[topic], int(round(t * 1e9)), ts.serialize_ros1(m, mtype))
    return path


def write_ros2(path: Path, sc: Scene, pose_kind: str = "pose_body", fl: Flaws = Flaws(), storage: str = "sqlite3",
               static_tf: list[tuple[str, str, np.ndarray]] = ()) -> Path:
    from rosbags.rosbag2 import StoragePlugin, Writer
    ts = typestore(False)
    conns = {}
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as w:
        rows = messages(ts, sc, pose_kind, fl, False)
        if static_tf:
            TF = ts.types["tf2_msgs/msg/TFMessage"]
            rows.insert(0, ("/tf_static", "tf2_msgs/msg/TFMessage", sc.t0, TF(transforms=[
                _transform(ts, sc.t0, a, b, T, False) for a, b, T in static_tf])))
        for topic, mtype, t, m in rows:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, mtype, typestore=ts)
            w.write(conns[topic], int(round(t * 1e9)), ts.serialize_cdr(m, mtype))
    return path


def write_mcap(path: Path, sc: Scene, pose_kind: str = "px4", fl: Flaws = Flaws()) -> Path:
    """A bare MCAP as a ROS 2 node's recorder writes it: ros2msg schemas, CDR messages."""
    from mcap.writer import Writer
    ts = typestore(False)
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="aermani-place tests")
        chans: dict[str, int] = {}
        for topic, mtype, t, m in messages(ts, sc, pose_kind, fl, False):
            if topic not in chans:
                text, _ = ts.generate_msgdef(mtype, ros_version=2)
                sid = w.register_schema(mtype, "ros2msg", text.encode())
                chans[topic] = w.register_channel(topic, "cdr", sid)
            ns = int(round(t * 1e9))
            w.add_message(chans[topic], log_time=ns, data=bytes(ts.serialize_cdr(m, mtype)), publish_time=ns)
        w.finish()
    return path


def write_tum(folder: Path, sc: Scene, fl: Flaws = Flaws()) -> Path:
    """A TUM RGB-D folder: rgb/ depth/ PNGs, the lists, groundtruth.txt = the colour camera's pose
    (tx ty tz qx qy qz qw, scalar last). Depth is written at the scene's own scale (raw values)."""
    (folder / "rgb").mkdir(parents=True)
    (folder / "depth").mkdir()
    rgb, dep = ["# color images", "# file: test", "# timestamp filename"], ["# depth maps", "#", "#"]
    for i, t in enumerate(sc.colour_t):
        cv2.imwrite(str(folder / "rgb" / f"{t:.6f}.png"), cv2.cvtColor(sc.colours[i], cv2.COLOR_RGB2BGR))
        rgb.append(f"{t:.6f} rgb/{t:.6f}.png")
    if not fl.no_depth:
        for i, t in enumerate(sc.depth_t):
            t = t + fl.skew_s
            cv2.imwrite(str(folder / "depth" / f"{t:.6f}.png"), sc.depths_raw[i])
            dep.append(f"{t:.6f} depth/{t:.6f}.png")
        (folder / "depth.txt").write_text("\n".join(dep) + "\n")
    gt = ["# ground truth trajectory", "# file: test", "# timestamp tx ty tz qx qy qz qw"]
    pose_t = sc.pose_t if not fl.pose_ends_early else [t for t in sc.pose_t if t < sc.colour_t[-2]]
    for t in pose_t:
        T = T_world_cam(t - 1700000000.0)
        w, x, y, z = matrix_to_quat(T[:3, :3])
        gt.append(f"{t:.6f} {T[0, 3]:.9f} {T[1, 3]:.9f} {T[2, 3]:.9f} {x:.9f} {y:.9f} {z:.9f} {w:.9f}")
    (folder / "rgb.txt").write_text("\n".join(rgb) + "\n")
    (folder / "groundtruth.txt").write_text("\n".join(gt) + "\n")
    return folder


def write_intrinsics(path: Path, sc: Scene) -> Path:
    path.write_text(json.dumps({**sc.intrinsics, "depth_scale": sc.depth_scale}))
    return path

