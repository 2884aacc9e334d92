"""A job's record as MCAP for Foxglove: pure (arrays and the stored JSON in, bytes out).

Why MCAP with JSON-schema'd foxglove messages (the `mcap` writer, no foxglove-sdk): `mcap` is
already a dependency (it reads recordings, vehicle/camera/recorded), pure Python; Foxglove
recognises its built-in schemas by name (foxglove.RawImage, foxglove.PointCloud, ...) in the
jsonschema encoding, with bytes fields base64 - so the record opens with images, clouds, poses and
the path drawn, and stays readable by any JSON tool. ROS 2 CDR would tie the reader to a ROS type
store for no gain here.

Time: the scene and the plan at the job's creation; the planned setpoints and the flown gripper
at the execution's confirm time + seconds since the flight's first moving phase (the clock both
the plan's t_s and flight.json's t share). Frames: `world` (z up, metres) and `scene_camera`
(OpenCV optical), linked by one FrameTransform (the scene's T_world_cam)."""
from __future__ import annotations

import base64
import io
import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pipeline.pose_stream import matrix_to_quat

WORLD, CAMERA = "world", "scene_camera"
_F32, _U8 = 7, 1           # foxglove.NumericType FLOAT32, UINT8


@dataclass
class RecordParts:
    """What a job's artefacts hold (absent parts are left out of the record)."""
    job_id: str
    t_scene_s: float                      # the job's creation (epoch seconds)
    color: np.ndarray                     # the scene's uint8 HxWx3 RGB
    depth_m: np.ndarray                   # float32 HxW
    K: np.ndarray                         # 3x3
    T_world_cam: np.ndarray
    scene_points: tuple[np.ndarray, np.ndarray] | None = None      # (N,3) world, (N,3) uint8
    edited_png: bytes | None = None
    object_points: np.ndarray | None = None                         # the object at P* (world)
    object_points_init: np.ndarray | None = None                    # the object at x_init
    p_init_world: list[float] | None = None
    p_star_world: list[float] | None = None
    trajectory: list[dict[str, Any]] = field(default_factory=list)  # plan samples {t_s, p_world, phase}
    t_flight_s: float | None = None                                 # the execution's confirm time (epoch)
    flown: list[list[float]] = field(default_factory=list)          # [t_s, x, y, z] of the gripper
    t_release_s: float | None = None


# --- schemas (JSON Schema of the foxglove messages used; Foxglove keys on the title) -----------
def _obj(**props) -> dict:
    return {"type": "object", "properties": props, "required": list(props)}


_TIME = _obj(sec={"type": "integer"}, nsec={"type": "integer"})
_VEC3 = _obj(x={"type": "number"}, y={"type": "number"}, z={"type": "number"})
_QUAT = _obj(x={"type": "number"}, y={"type": "number"}, z={"type": "number"}, w={"type": "number"})
_POSE = _obj(position=_VEC3, orientation=_QUAT)
_COLOR = _obj(r={"type": "number"}, g={"type": "number"}, b={"type": "number"}, a={"type": "number"})
_BYTES = {"type": "string", "contentEncoding": "base64"}
_NUMS = {"type": "array", "items": {"type": "number"}}
SCHEMAS: dict[str, dict] = {
    "foxglove.RawImage": _obj(timestamp=_TIME, frame_id={"type": "string"}, width={"type": "integer"},
                              height={"type": "integer"}, encoding={"type": "string"}, step={"type": "integer"},
                              data=_BYTES),
    "foxglove.CompressedImage": _obj(timestamp=_TIME, frame_id={"type": "string"}, data=_BYTES,
                                     format={"type": "string"}),
    "foxglove.CameraCalibration": _obj(timestamp=_TIME, frame_id={"type": "string"}, width={"type": "integer"},
                                       height={"type": "integer"}, distortion_model={"type": "string"}, D=_NUMS,
                                       K=_NUMS, R=_NUMS, P=_NUMS),
    "foxglove.FrameTransforms": _obj(transforms={"type": "array", "items": _obj(
        timestamp=_TIME, parent_frame_id={"type": "string"}, child_frame_id={"type": "string"},
        translation=_VEC3, rotation=_QUAT)}),
    "foxglove.PointCloud": _obj(timestamp=_TIME, frame_id={"type": "string"}, pose=_POSE,
                                point_stride={"type": "integer"},
                                fields={"type": "array", "items": _obj(name={"type": "string"},
                                                                       offset={"type": "integer"},
                                                                       type={"type": "integer"})}, data=_BYTES),
    "foxglove.PoseInFrame": _obj(timestamp=_TIME, frame_id={"type": "string"}, pose=_POSE),
    "foxglove.PosesInFrame": _obj(timestamp=_TIME, frame_id={"type": "string"},
                                  poses={"type": "array", "items": _POSE}),
    "foxglove.SceneUpdate": _obj(deletions={"type": "array"}, entities={"type": "array", "items": _obj(
        timestamp=_TIME, frame_id={"type": "string"}, id={"type": "string"}, lifetime=_TIME,
        frame_locked={"type": "boolean"}, spheres={"type": "array", "items": _obj(pose=_POSE, size=_VEC3, color=_COLOR)},
        texts={"type": "array", "items": _obj(pose=_POSE, billboard={"type": "boolean"}, font_size={"type": "number"},
                                              scale_invariant={"type": "boolean"}, color=_COLOR,
                                              text={"type": "string"})})}),
}
for _name, _s in SCHEMAS.items():
    _s["title"] = _name


# --- messages ------------------------------------------------------------------------------------
def _time(t_s: float) -> dict:
    ns = int(round(t_s * 1e9))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _b64(b: bytes) -> str:
    return base64.b64encode(b).decode()


def _pose(p, R=None) -> dict:
    w, x, y, z = matrix_to_quat(np.eye(3) if R is None else R)
    return {"position": {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])},
            "orientation": {"x": float(x), "y": float(y), "z": float(z), "w": float(w)}}


def raw_image(t_s: float, img: np.ndarray, encoding: str) -> dict:
    a = np.ascontiguousarray(img)
    h, w = a.shape[:2]
    return {"timestamp": _time(t_s), "frame_id": CAMERA, "width": w, "height": h, "encoding": encoding,
            "step": a.nbytes // h, "data": _b64(a.tobytes())}


def point_cloud(t_s: float, p: np.ndarray, rgb: np.ndarray | None) -> dict:
    """x, y, z float32 and red, green, blue, alpha uint8 per point: a 16-byte stride."""
    n = len(p)
    rec = np.zeros(n, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("c", "u1", 4)])
    rec["x"], rec["y"], rec["z"] = p[:, 0], p[:, 1], p[:, 2]
    rec["c"] = 255
    if rgb is not None:
        rec["c"][:, :3] = rgb
    else:
        rec["c"][:, :3] = (255, 140, 0)
    fields = [{"name": k, "offset": o, "type": _F32} for k, o in (("x", 0), ("y", 4), ("z", 8))] + \
        [{"name": k, "offset": 12 + i, "type": _U8} for i, k in enumerate(("red", "green", "blue", "alpha"))]
    return {"timestamp": _time(t_s), "frame_id": WORLD, "pose": _pose((0, 0, 0)), "point_stride": 16,
            "fields": fields, "data": _b64(rec.tobytes())}


def _sphere_entity(t_s: float, key: str, p, rgba, label: str) -> dict:
    c = dict(zip("rgba", rgba))
    return {"timestamp": _time(t_s), "frame_id": WORLD, "id": key, "lifetime": _time(0), "frame_locked": False,
            **{k: [] for k in ("metadata", "arrows", "cubes", "cylinders", "lines", "triangles", "models")},
            "spheres": [{"pose": _pose(p), "size": {"x": 0.03, "y": 0.03, "z": 0.03}, "color": c}],
            "texts": [{"pose": _pose(np.asarray(p, float) + [0, 0, 0.05]), "billboard": True, "font_size": 14.0,
                       "scale_invariant": True, "color": c, "text": label}]}


def messages(r: RecordParts) -> list[tuple[str, str, float, dict]]:
    """(topic, schema, t_s, message) of everything the job holds."""
    t = r.t_scene_s
    T = np.asarray(r.T_world_cam, float)
    cam = _pose(T[:3, 3], T[:3, :3])
    out = [("/tf", "foxglove.FrameTransforms", t, {"transforms": [{
        "timestamp": _time(t), "parent_frame_id": WORLD, "child_frame_id": CAMERA,
        "translation": cam["position"], "rotation": cam["orientation"]}]}),
        ("/scene/image", "foxglove.RawImage", t, raw_image(t, r.color, "rgb8")),
        ("/scene/depth", "foxglove.RawImage", t, raw_image(t, r.depth_m.astype("<f4"), "32FC1"))]
    h, w = r.depth_m.shape
    K = np.asarray(r.K, float)
    P = np.hstack([K, np.zeros((3, 1))])
    out.append(("/scene/calibration", "foxglove.CameraCalibration", t, {
        "timestamp": _time(t), "frame_id": CAMERA, "width": w, "height": h, "distortion_model": "plumb_bob",
        "D": [0.0] * 5, "K": K.reshape(-1).tolist(), "R": np.eye(3).reshape(-1).tolist(), "P": P.reshape(-1).tolist()}))
    if r.edited_png is not None:
        out.append(("/edited/image", "foxglove.CompressedImage", t,
                    {"timestamp": _time(t), "frame_id": CAMERA, "data": _b64(r.edited_png), "format": "png"}))
    if r.scene_points is not None:
        out.append(("/scene/points", "foxglove.PointCloud", t, point_cloud(t, *r.scene_points)))
    if r.object_points is not None:
        out.append(("/object/points", "foxglove.PointCloud", t, point_cloud(t, r.object_points, None)))
    if r.object_points_init is not None:
        out.append(("/object/points_init", "foxglove.PointCloud", t, point_cloud(t, r.object_points_init, None)))
    ents = []
    if r.p_init_world is not None:
        ents.append(_sphere_entity(t, "p_init", r.p_init_world, (0.35, 0.65, 1.0, 1.0), "P_init"))
    if r.p_star_world is not None:
        ents.append(_sphere_entity(t, "p_star", r.p_star_world, (0.25, 0.75, 0.3, 1.0), "P*"))
    if ents:
        out.append(("/placement/points", "foxglove.SceneUpdate", t, {"deletions": [], "entities": ents}))
    if r.trajectory:
        out.append(("/plan/trajectory", "foxglove.PosesInFrame", t, {
            "timestamp": _time(t), "frame_id": WORLD, "poses": [_pose(s["p_world"]) for s in r.trajectory]}))
        t0 = r.t_flight_s if r.t_flight_s is not None else t
        for s in r.trajectory:
            out.append(("/plan/setpoints", "foxglove.PoseInFrame", t0 + s["t_s"],
                        {"timestamp": _time(t0 + s["t_s"]), "frame_id": WORLD, "pose": _pose(s["p_world"])}))
    if r.flown and r.t_flight_s is not None:
        for ts, x, y, z in r.flown:
            tt = r.t_flight_s + ts
            out.append(("/flight/gripper", "foxglove.PoseInFrame", tt,
                        {"timestamp": _time(tt), "frame_id": WORLD, "pose": _pose((x, y, z))}))
        if r.t_release_s is not None:
            tt = r.t_flight_s + r.t_release_s
            i = int(np.argmin([abs(f[0] - r.t_release_s) for f in r.flown]))
            out.append(("/flight/release", "foxglove.PoseInFrame", tt,
                        {"timestamp": _time(tt), "frame_id": WORLD, "pose": _pose(r.flown[i][1:])}))
    return out


def mcap_bytes(r: RecordParts) -> bytes:
    from mcap.writer import CompressionType, Writer
    buf = io.BytesIO()
    w = Writer(buf, compression=CompressionType.ZSTD)
    w.start(profile="", library="aermani-place")
    schema_ids: dict[str, int] = {}
    channels: dict[str, int] = {}
    for topic, schema, t_s, msg in sorted(messages(r), key=lambda m: m[2]):
        if schema not in schema_ids:
            schema_ids[schema] = w.register_schema(schema, "jsonschema", json.dumps(SCHEMAS[schema]).encode())
        if topic not in channels:
            channels[topic] = w.register_channel(topic, "json", schema_ids[schema], metadata={"job_id": r.job_id})
        ns = int(round(t_s * 1e9))
        w.add_message(channels[topic], log_time=ns, data=json.dumps(msg).encode(), publish_time=ns)
    w.finish()
    return buf.getvalue()


def read_ply(data: bytes) -> np.ndarray:
    """The x y z columns of an ASCII PLY as artefacts.ply_bytes writes it."""
    text = data.decode()
    head, _, body = text.partition("end_header\n")
    n = next(int(line.split()[2]) for line in head.splitlines() if line.startswith("element vertex"))
    if n == 0:
        return np.zeros((0, 3))
    return np.loadtxt(io.StringIO(body), ndmin=2)[:n, :3]
