"""ROS 1 bags, ROS 2 bags (sqlite3 or mcap storage) and bare MCAP files, read through rosbags'
AnyReader, as a Recording.

Topics are found by message type: colour = the Image / CompressedImage topic whose encoding is a
colour one, depth = the one whose encoding is depth (16UC1, 32FC1, compressedDepth), camera info by
the image's namespace or frame id, the pose by its type (Odometry, PoseStamped, TF, PX4
VehicleOdometry). When a role has several candidates the user names it (`topics`: colour, depth,
colour_info, depth_info, pose; `pose_child` for TF). Stamps are the messages' header stamps (PX4:
timestamp_sample), read straight off the serialized bytes so an image is decoded only when taken."""
from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from pipeline.pose_stream import pose_matrix

from . import messages as M
from .base import Recording
from .errors import RecordingError
from .match import sort_poses

IMAGE = ("sensor_msgs/msg/Image", "sensor_msgs/Image")
COMPRESSED = ("sensor_msgs/msg/CompressedImage", "sensor_msgs/CompressedImage")
INFO = ("sensor_msgs/msg/CameraInfo", "sensor_msgs/CameraInfo")
ODOM = ("nav_msgs/msg/Odometry", "nav_msgs/Odometry")
POSE = ("geometry_msgs/msg/PoseStamped", "geometry_msgs/PoseStamped")
TF = ("tf2_msgs/msg/TFMessage", "tf2_msgs/TFMessage", "tf/tfMessage")
PX4 = (M.PX4_VEHICLE_ODOMETRY, "px4_msgs/VehicleOdometry")
POSE_TYPES = ODOM + POSE + TF + PX4
DEPTH_WORDS = ("16UC1", "32FC1", "mono16", "compressedDepth")
WINDOW_S = 0.3         # read around the frame (bag time): 9 frames each side at 30 Hz, a pose bracket at >= 4 Hz


def _never(_: int):
    raise AssertionError("a bag's recording is read through its window (Recording.narrow)")


def norm_type(t: str) -> str:
    return t.replace("/msg/", "/")


def open_bag(path: Path, topics: dict[str, str], T_world_home: np.ndarray | None = None,
             pose_frame: str | None = None, pose_child: str | None = None) -> Recording:
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    from rosbags.typesys.msg import get_types_from_msg
    store = get_typestore(Stores.ROS2_HUMBLE)
    store.register(get_types_from_msg(M.PX4_VEHICLE_ODOMETRY_MSG, M.PX4_VEHICLE_ODOMETRY))
    kind = "ros1" if path.suffix == ".bag" else "mcap" if path.suffix == ".mcap" else "ros2"
    try:
        reader = AnyReader([path], default_typestore=store)
        reader.open()
    except Exception as e:  # rosbags raises several types for a damaged file
        raise RecordingError("truncated", f"cannot read {path} as a {kind} recording ({e}): the file is cut "
                                          "short or damaged (an interrupted recording: `rosbag reindex` / "
                                          "`ros2 bag reindex` / `mcap recover` it)") from None
    if M.PX4_VEHICLE_ODOMETRY not in reader.typestore.fielddefs:   # a bag without its definition
        reader.typestore.register(get_types_from_msg(M.PX4_VEHICLE_ODOMETRY_MSG, M.PX4_VEHICLE_ODOMETRY))
    try:
        idx = _BagIndex(reader, path, kind, topics, T_world_home, pose_frame, pose_child)
        idx._base = idx.recording()
        return idx._base
    except RecordingError:
        reader.close()
        raise
    except Exception as e:
        reader.close()
        raise RecordingError("truncated", f"reading {path} failed ({type(e).__name__}: {e}): the file is cut "
                                          "short or damaged") from None


def raw_stamp_s(raw: bytes, is2: bool) -> float:
    """The header stamp of a serialized message that starts with std_msgs/Header."""
    if is2:
        if raw[1] != 1:          # big-endian CDR
            sec, nsec = struct.unpack_from(">iI", raw, 4)
        else:
            sec, nsec = struct.unpack_from("<iI", raw, 4)
    else:                        # ROS 1: uint32 seq, then the stamp
        sec, nsec = struct.unpack_from("<II", raw, 4)
    return sec + nsec * 1e-9


def _stamp(h) -> float:
    return h.stamp.sec + h.stamp.nanosec * 1e-9


class _BagIndex:
    def __init__(self, reader, path: Path, kind: str, topics: dict[str, str], T_world_home, pose_frame, pose_child):
        self.r, self.path, self.kind, self.flags = reader, path, kind, topics
        self.T_world_home, self.pose_frame_flag, self.pose_child = T_world_home, pose_frame, pose_child
        self.by_topic: dict[str, list] = {}
        for c in reader.connections:
            self.by_topic.setdefault(c.topic, []).append(c)

    # -- reading --------------------------------------------------------------------------------
    def _type(self, topic: str) -> str:
        return self.by_topic[topic][0].msgtype

    def _msgs(self, topic: str, start: int | None = None, stop: int | None = None):
        for conn, t_ns, raw in self.r.messages(connections=self.by_topic[topic], start=start, stop=stop):
            yield conn, t_ns, raw

    def _first(self, topic: str):
        for conn, _, raw in self._msgs(topic):
            return self.r.deserialize(raw, conn.msgtype)
        return None

    def _flag_topic(self, role: str) -> str | None:
        t = self.flags.get(role)
        if t is not None and t not in self.by_topic:
            reason = {"colour": "no_colour", "depth": "no_depth", "pose": "no_pose"}.get(role, "no_camera_info")
            raise RecordingError(reason, f"--{role.replace('_', '-')}-topic {t}: no such topic in {self.path} "
                                         f"(it has {', '.join(sorted(self.by_topic))})")
        return t

    # -- topics by type -------------------------------------------------------------------------
    def _image_topics(self) -> tuple[list[str], list[str]]:
        colour, depth = [], []
        for topic, conns in self.by_topic.items():
            if conns[0].msgtype not in IMAGE + COMPRESSED:
                continue
            m = self._first(topic)
            if m is None:
                continue
            enc = m.encoding if conns[0].msgtype in IMAGE else m.format
            (depth if any(w in enc for w in DEPTH_WORDS) else colour).append(topic)
        return sorted(colour), sorted(depth)

    def _pick(self, role: str, candidates: list[str], what: str, reason: str) -> str:
        t = self._flag_topic(role)
        if t is not None:
            return t
        if not candidates:
            have = ", ".join(f"{k} ({norm_type(v[0].msgtype)})" for k, v in sorted(self.by_topic.items()))
            raise RecordingError(reason, f"{self.path} has no {what} topic (it has {have or 'no topics'})")
        if len(candidates) > 1:
            raise RecordingError("ambiguous_topic", f"{self.path} has several {what} topics ({', '.join(candidates)}): "
                                                    f"name one with --{role.replace('_', '-')}-topic")
        return candidates[0]

    def _info_for(self, image_topic: str, frame_id: str, role: str, required: bool,
                  exclude: str | None = None) -> str | None:
        t = self._flag_topic(role)
        if t is not None:
            return t
        infos = [k for k, v in self.by_topic.items() if v[0].msgtype in INFO and k != exclude]
        ns = image_topic.rsplit("/", 1)[0]
        same_ns = [k for k in infos if k.rsplit("/", 1)[0] == ns]
        if len(same_ns) == 1:
            return same_ns[0]
        same_frame = [k for k in infos if (m := self._first(k)) is not None and m.header.frame_id == frame_id]
        if len(same_frame) == 1:
            return same_frame[0]
        if required and len(infos) == 1:
            return infos[0]
        if required:
            raise RecordingError("no_camera_info" if not infos else "ambiguous_topic",
                                 f"{self.path} has no CameraInfo for {image_topic} (frame {frame_id!r})"
                                 + (f" among {', '.join(infos)}: name it with --colour-info-topic" if infos else
                                    ": record its camera_info topic or pass --intrinsics FILE"))
        return None

    # -- the recording --------------------------------------------------------------------------
    def recording(self) -> Recording:
        colours, depths = self._image_topics()
        ct = self._pick("colour", colours, "colour image (sensor_msgs/Image rgb8/bgr8/mono8 or CompressedImage)",
                        "no_colour")
        dt = self._pick("depth", depths, "depth image (sensor_msgs/Image 16UC1 / 32FC1)", "no_depth")
        c_first, d_first = self._first(ct), self._first(dt)
        c_frame, d_frame = c_first.header.frame_id, d_first.header.frame_id
        if self.flags.get("intrinsics_K") is not None:
            K_colour, ci = self.flags["intrinsics_K"], "--intrinsics"
        else:
            ci = self._info_for(ct, c_frame, "colour_info", True)
            m = self._first(ci)
            K_colour = M.intrinsics_from_camera_info(m.width, m.height, m.k if hasattr(m, "k") else m.K, ci)
        di = self._info_for(dt, d_frame, "depth_info", False, exclude=ci) if d_frame != c_frame or \
            self.flags.get("depth_info") else None
        K_depth = None
        if di is not None:
            m = self._first(di)
            K_depth = M.intrinsics_from_camera_info(m.width, m.height, m.k if hasattr(m, "k") else m.K, di)
        T_cd = self._static_transform(c_frame, d_frame) if K_depth is not None else None
        if K_depth is not None and T_cd is None and d_frame != c_frame:
            raise RecordingError("no_extrinsics", f"depth ({dt}, frame {d_frame!r}) and colour ({ct}, frame "
                                                  f"{c_frame!r}) are different cameras and the recording has no "
                                                  f"tf_static between them to register depth: record /tf_static")
        pt = self._pick("pose", [k for k, v in self.by_topic.items() if v[0].msgtype in POSE_TYPES
                                 and not k.endswith("tf_static")], "pose (Odometry, PoseStamped, TF, VehicleOdometry)",
                        "no_pose")
        topics = {"colour": ct, "depth": dt, "colour_info": ci, "pose": pt}
        if di:
            topics["depth_info"] = di
        self.roles, self.c_frame = topics, c_frame
        first = self._first_raw(ct)
        if first is None:
            raise RecordingError("no_colour", f"{ct} holds no colour image")
        t_first, t_first_ns = first
        self.latency_ns = t_first_ns - int(round(t_first * 1e9))     # bag (receive) time - header stamp
        t_last = (self.r.end_time - self.latency_ns) * 1e-9
        empty = np.zeros(0)
        return Recording(str(self.path), self.kind, empty, empty, _never, _never, K_colour, [], "camera", topics,
                         K_depth, T_cd, self.r.close, narrow=self.window, t_first_s=t_first, t_last_s=t_last,
                         all_poses=lambda: self._poses(pt, c_frame)[0])

    def window(self, at_s: float) -> Recording:
        """The recording around the frame `at_s` after the first colour frame: colour, depth and pose
        messages within WINDOW_S (bag time) of it, read in one pass (a compressed chunk is opened
        once); the whole stream of a role whose window does not hold the frame."""
        base = self._base
        target = base.t_first_s + at_s
        centre_ns = int(round(target * 1e9)) + self.latency_ns
        ct, dt, pt = self.roles["colour"], self.roles["depth"], self.roles["pose"]
        half = int(WINDOW_S * 1e9)
        conns = self.by_topic[ct] + self.by_topic[dt] + self.by_topic[pt]
        got: dict[str, list] = {ct: [], dt: [], pt: []}
        for conn, t_ns, raw in self.r.messages(connections=conns, start=centre_ns - half, stop=centre_ns + half):
            got[conn.topic].append((conn, t_ns, raw))
        c_idx = sorted((raw_stamp_s(raw, self.r.is2), t_ns) for _, t_ns, raw in got[ct])
        if not c_idx or min(abs(s - target) for s, _ in c_idx) > WINDOW_S / 2:
            c_idx = self._stamps(ct)                    # a gap in the colour stream, or a latency beyond the window
        i = min(range(len(c_idx)), key=lambda k: abs(c_idx[k][0] - target)) if c_idx else 0
        t_frame = c_idx[i][0] if c_idx else target
        d_idx = sorted((raw_stamp_s(raw, self.r.is2), t_ns) for _, t_ns, raw in got[dt])
        if not d_idx or min(abs(s - t_frame) for s, _ in d_idx) > WINDOW_S / 2:
            d_idx = self._stamps(dt)
        poses, frame = self._poses(pt, self.c_frame, got[pt])
        if not poses or poses[0].t_s > t_frame or poses[-1].t_s < t_frame:
            poses, frame = self._poses(pt, self.c_frame)  # the frame is not bracketed here: the whole stream
        return Recording(base.path, base.kind, np.array([s for s, _ in c_idx]), np.array([s for s, _ in d_idx]),
                         lambda k: self._load(ct, c_idx[k], colour=True), lambda k: self._load(dt, d_idx[k], colour=False),
                         base.K_colour, poses, frame, base.topics, base.K_depth, base.T_colour_depth, base.close,
                         t_first_s=base.t_first_s, t_last_s=base.t_last_s)

    def _first_raw(self, topic: str) -> tuple[float, int] | None:
        for _, t_ns, raw in self._msgs(topic):
            return raw_stamp_s(raw, self.r.is2), t_ns
        return None

    def _stamps(self, topic: str) -> list[tuple[float, int]]:
        return sorted((raw_stamp_s(raw, self.r.is2), t_ns) for _, t_ns, raw in self._msgs(topic))

    def _load(self, topic: str, entry: tuple[float, int], colour: bool):
        stamp, t_ns = entry
        for conn, _, raw in self._msgs(topic, t_ns, t_ns + 1):
            if abs(raw_stamp_s(raw, self.r.is2) - stamp) > 1e-9:
                continue
            m = self.r.deserialize(raw, conn.msgtype)
            if conn.msgtype in COMPRESSED:
                return M.colour_from_compressed(m.format, m.data, topic) if colour else \
                    M.depth_from_compressed(m.format, m.data, topic)
            if colour:
                return M.colour_from_image(m.encoding, m.height, m.width, m.step, m.data, topic)
            return M.depth_from_image(m.encoding, m.height, m.width, m.step, m.data, bool(m.is_bigendian), topic)
        raise RecordingError("truncated", f"{topic}: the message at t={stamp:.3f} s is indexed but cannot be read")

    def _static_transform(self, parent: str, child: str) -> np.ndarray | None:
        """T_parent_child from the tf_static topics: direct, inverse, or through one common parent."""
        edges: dict[tuple[str, str], np.ndarray] = {}
        for topic in [k for k in self.by_topic if k.endswith("tf_static")]:
            for conn, _, raw in self._msgs(topic):
                for tr in self.r.deserialize(raw, conn.msgtype).transforms:
                    edges[(tr.header.frame_id, tr.child_frame_id)] = _transform_matrix(tr.transform)
        if (parent, child) in edges:
            return edges[(parent, child)]
        if (child, parent) in edges:
            return np.linalg.inv(edges[(child, parent)])
        for (a, b), T_ab in edges.items():
            if b == parent and (a, child) in edges:
                return np.linalg.inv(T_ab) @ edges[(a, child)]
        return None

    def _poses(self, topic: str, camera_frame: str, msgs: list | None = None):
        """The pose samples of `msgs` (conn, t_ns, raw), else of the whole topic, and whose pose they are."""
        mtype = self._type(topic)
        out, children = [], set()
        for conn, _, raw in (self._msgs(topic) if msgs is None else msgs):
            m = self.r.deserialize(raw, conn.msgtype)
            if mtype in ODOM:
                children.add(m.child_frame_id)
                p = m.pose.pose
                out.append(M.ros_pose_sample(_stamp(m.header), _xyz(p.position), _xyzw(p.orientation)))
            elif mtype in POSE:
                p = m.pose
                out.append(M.ros_pose_sample(_stamp(m.header), _xyz(p.position), _xyzw(p.orientation)))
            elif mtype in PX4:
                out.append(M.px4_odometry_sample(int(m.timestamp_sample), m.position, m.q, m.reset_counter,
                                                 self.T_world_home))
            else:
                for tr in m.transforms:
                    children.add(tr.child_frame_id)
                    out.append((tr.child_frame_id, M.ros_pose_sample(_stamp(tr.header), _xyz(tr.transform.translation),
                                                                     _xyzw(tr.transform.rotation))))
        if mtype in TF:
            child = self.pose_child or (camera_frame if camera_frame in children else
                                        next(iter(children)) if len(children) == 1 else None)
            if child is None:
                raise RecordingError("ambiguous_topic", f"{topic} moves several frames ({', '.join(sorted(children))}) "
                                                        "and none is the camera's: name one with --pose-child FRAME")
            out = [s for c, s in out if c == child]
            children = {child}
        frame = self.pose_frame_flag or ("body" if mtype in POSE + PX4 or camera_frame not in children else "camera")
        return sort_poses(out), frame


def _xyz(v) -> tuple[float, float, float]:
    return (float(v.x), float(v.y), float(v.z))


def _xyzw(q) -> tuple[float, float, float, float]:
    return (float(q.x), float(q.y), float(q.z), float(q.w))


def _transform_matrix(t) -> np.ndarray:
    x, y, z, w = _xyzw(t.rotation)
    return pose_matrix(_xyz(t.translation), (w, x, y, z))

