"""`aermani-place capture` on real recordings written here from the real RGB-D frames: a ROS 1 bag,
ROS 2 bags (sqlite3, mcap storage), a bare MCAP and a TUM folder, each with a moving camera and
jittered stamps. Colour and depth come back exactly, T_world_cam within 1 mm / 0.1 deg of the
trajectory at the frame's time; every bad recording is refused with its reason, exit 2, nothing
written."""
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from cli import main
from pipeline.pose_stream import rotation_angle_deg
from pipeline.task import load_task

from . import recordings as R

PROFILE = str(Path(__file__).resolve().parents[3] / "vehicle" / "profiles" / "lab-mocap.example.toml")
T0 = 1700000000.0


@pytest.fixture(scope="module")
def scene(rgbd_real):
    return R.real_scene(rgbd_real)


def capture(src, out: Path, *flags) -> tuple[int, dict]:
    import contextlib
    import io
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["capture", str(src), "--out", str(out), "--json", *map(str, flags)])
    return rc, json.loads(buf.getvalue().strip().splitlines()[-1])


WRITERS = {
    "ros1-odometry-camera": (lambda d, sc: R.write_ros1(d / "rec.bag", sc, "odom_camera"), []),
    "ros2-sqlite3-posestamped-body": (lambda d, sc: R.write_ros2(d / "rec", sc, "pose_body"), ["--profile", PROFILE]),
    "ros2-mcap-tf-camera": (lambda d, sc: R.write_ros2(d / "rec", sc, "tf_camera", storage="mcap"), []),
    "mcap-px4-vehicleodometry-body": (lambda d, sc: R.write_mcap(d / "rec.mcap", sc, "px4"), ["--profile", PROFILE]),
    "tum": (lambda d, sc: R.write_tum(d / "tum", sc), ["--intrinsics", "INTR"]),
}


@pytest.mark.parametrize("fmt", list(WRITERS))
def test_capture_recovers_each_frame_and_its_camera_pose(fmt, scene, tmp_path):
    write, flags = WRITERS[fmt]
    src = write(tmp_path, scene)
    flags = [str(R.write_intrinsics(tmp_path / "intr.json", scene)) if f == "INTR" else f for f in flags]
    for i, t_colour in enumerate(scene.colour_t):
        out = tmp_path / f"task{i}"
        rc, rep = capture(src, out, "--at", t_colour - scene.colour_t[0], *flags)
        assert rc == 0, rep
        assert abs(rep["t_s"] - t_colour) < 2e-6                 # the frame nearest --at
        assert rep["skew_ms"] == pytest.approx((scene.depth_t[i] - t_colour) * 1000, abs=2e-3)
        doc = json.loads((out / "task.json").read_text())
        colour = cv2.cvtColor(cv2.imread(str(out / "scene_color.png")), cv2.COLOR_BGR2RGB)
        depth = cv2.imread(str(out / "scene_depth.png"), cv2.IMREAD_UNCHANGED)
        assert np.array_equal(colour, scene.colours[i])
        if fmt == "tum":   # TUM PNGs keep their own scale; bags carry 16UC1 millimetres (REP 118)
            assert doc["scene"]["depth_scale"] == scene.depth_scale and np.array_equal(depth, scene.depths_raw[i])
        else:
            assert doc["scene"]["depth_scale"] == 1000.0 and np.array_equal(depth, scene.depth_mm(i))
        T_true = R.T_world_cam(rep["t_s"] - T0)
        T = np.asarray(doc["scene"]["T_world_cam"])
        assert np.linalg.norm(T[:3, 3] - T_true[:3, 3]) < 1e-3
        assert rotation_angle_deg(T[:3, :3], T_true[:3, :3]) < 0.1
        task = load_task(out)                          # the pipeline reads it
        assert task.scene.intrinsics.to_dict() == {k: float(v) if k[0] in "fc" else v
                                                   for k, v in scene.intrinsics.items()}


def test_float_depth_keeps_its_values_at_the_chosen_scale(scene, tmp_path):
    src = R.write_ros2(tmp_path / "rec", scene, "tf_camera", R.Flaws(depth_encoding="32FC1"))
    rc, rep = capture(src, tmp_path / "t", "--depth-scale", scene.depth_scale)
    assert rc == 0, rep
    depth = cv2.imread(str(tmp_path / "t" / "scene_depth.png"), cv2.IMREAD_UNCHANGED)
    assert np.array_equal(depth, scene.depths_raw[0])


def test_compressed_colour_is_decoded(scene, tmp_path):
    src = R.write_ros1(tmp_path / "r.bag", scene, "odom_camera", R.Flaws(colour_compressed="png"))
    rc, rep = capture(src, tmp_path / "t", "--at", scene.colour_t[2] - scene.colour_t[0])
    assert rc == 0 and rep["topics"]["colour"] == "/camera/color/image_raw/compressed", rep
    assert rep["topics"]["colour_info"] == "/camera/color/camera_info"      # found by the image's frame id
    assert np.array_equal(load_task(tmp_path / "t").scene.color, scene.colours[2])   # png: lossless


def test_compressed_depth_is_decoded(scene, tmp_path):
    src = R.write_ros2(tmp_path / "r", scene, "tf_camera", R.Flaws(depth_compressed=True), storage="mcap")
    rc, rep = capture(src, tmp_path / "t", "--at", scene.colour_t[1] - scene.colour_t[0])
    assert rc == 0 and rep["topics"]["depth"].endswith("/compressedDepth"), rep
    depth = cv2.imread(str(tmp_path / "t" / "scene_depth.png"), cv2.IMREAD_UNCHANGED)
    assert np.array_equal(depth, scene.depth_mm(1))


def test_depth_of_another_camera_is_registered_to_colour(scene, tmp_path):
    """Depth recorded by a half-resolution camera 2 cm to the colour camera's left, with its own
    CameraInfo and the tf_static between them: captured depth lands on the colour pixels."""
    from vehicle.camera.recorded.match import register_depth
    from pipeline.geometry import CameraIntrinsics
    K = CameraIntrinsics(**scene.intrinsics)
    Kd = K.scaled(K.width // 2, K.height // 2)
    T_cd = np.eye(4)
    T_cd[0, 3] = -0.02
    d_true = scene.depth_m(0)
    # what the depth camera saw: the colour view's depth re-projected into it
    seen = register_depth(d_true, K, Kd, np.linalg.inv(T_cd))
    sc = R.Scene(scene.colours[:1], [np.round(seen * 1000).astype(np.uint16)], 1000.0, scene.intrinsics,
                 colour_t=scene.colour_t[:1], depth_t=scene.depth_t[:1], pose_t=scene.pose_t)
    src = _write_two_camera_bag(tmp_path / "rec", sc, Kd, T_cd)
    rc, rep = capture(src, tmp_path / "t")
    assert rc == 0 and rep["registered"] and rep["topics"]["depth_info"] == "/camera/depth/camera_info", rep
    got = load_task(tmp_path / "t").scene.depth_m
    both = (got > 0) & (d_true > 0)
    assert both.mean() > 0.15                  # a half-resolution depth covers about a quarter of the pixels
    assert np.median(np.abs(got[both] - d_true[both])) < 0.01


def _write_two_camera_bag(path, sc, Kd, T_cd):
    from rosbags.rosbag2 import Writer
    ts = R.typestore(False)
    rows = [r for r in R.messages(ts, sc, "tf_camera", R.Flaws(), False) if "depth" not in r[0]]
    for t, d in zip(sc.depth_t, sc.depths_raw):
        rows.append(("/camera/depth/image_raw", "sensor_msgs/msg/Image", t, R._image(ts, t, R.DEPTH_FRAME, d, "16UC1", False)))
        rows.append(("/camera/depth/camera_info", "sensor_msgs/msg/CameraInfo", t,
                     R._info(ts, t, R.DEPTH_FRAME, {"fx": Kd.fx, "fy": Kd.fy, "cx": Kd.cx, "cy": Kd.cy,
                                                    "width": Kd.width, "height": Kd.height}, False)))
    TF = ts.types["tf2_msgs/msg/TFMessage"]
    rows.insert(0, ("/tf_static", "tf2_msgs/msg/TFMessage", sc.t0, TF(transforms=[
        R._transform(ts, sc.t0, R.COLOUR_FRAME, R.DEPTH_FRAME, T_cd, False)])))
    conns = {}
    with Writer(path, version=9) as w:
        for topic, mtype, t, m in sorted(rows, key=lambda r: r[2]):
            if topic not in conns:
                conns[topic] = w.add_connection(topic, mtype, typestore=ts)
            w.write(conns[topic], int(round(t * 1e9)), ts.serialize_cdr(m, mtype))
    return path


def _truncate(path: Path) -> Path:
    f = next(path.glob("*.mcap")) if path.is_dir() else path
    data = f.read_bytes()
    f.write_bytes(data[: len(data) // 2])
    return path


BAD = {
    "no depth topic": (lambda d, sc: R.write_ros2(d / "r", sc, "tf_camera", R.Flaws(no_depth=True)), [], "no_depth"),
    "no CameraInfo": (lambda d, sc: R.write_ros1(d / "r.bag", sc, "odom_camera", R.Flaws(no_info=True)), [],
                      "no_camera_info"),
    "depth of another size, nothing to register it": (
        lambda d, sc: R.write_ros1(d / "r.bag", sc, "odom_camera", R.Flaws(depth_half_size=True)), [], "size_mismatch"),
    "pose topic ending before the frame": (
        lambda d, sc: R.write_mcap(d / "r.mcap", sc, "px4", R.Flaws(pose_ends_early=True)),
        ["--profile", PROFILE, "--at", "LAST"], "pose_ends"),
    "skew over the bound": (lambda d, sc: R.write_ros2(d / "r", sc, "tf_camera", R.Flaws(skew_s=0.05)), [], "skew"),
    "unknown encoding": (lambda d, sc: R.write_ros1(d / "r.bag", sc, "odom_camera", R.Flaws(colour_encoding="yuv422")),
                         [], "unknown_encoding"),
    "truncated ROS 1 bag": (lambda d, sc: _truncate(R.write_ros1(d / "r.bag", sc)), [], "truncated"),
    "truncated MCAP": (lambda d, sc: _truncate(R.write_mcap(d / "r.mcap", sc)), ["--profile", PROFILE], "truncated"),
    "truncated ROS 2 mcap bag": (lambda d, sc: _truncate(R.write_ros2(d / "r", sc, storage="mcap")),
                                 ["--profile", PROFILE], "truncated"),
    "--at past the recording": (lambda d, sc: R.write_ros1(d / "r.bag", sc), ["--at", "5"], "no_colour"),
    "no such --depth-topic": (lambda d, sc: R.write_ros1(d / "r.bag", sc), ["--depth-topic", "/nope"], "no_depth"),
    "body pose without T_body_cam": (lambda d, sc: R.write_ros2(d / "r", sc, "pose_body"), [], "no_extrinsics"),
    "TUM without depth.txt": (lambda d, sc: R.write_tum(d / "tum", sc, R.Flaws(no_depth=True)), ["--intrinsics", "INTR"],
                              "no_depth"),
    "TUM without intrinsics": (lambda d, sc: R.write_tum(d / "tum", sc), [], "no_camera_info"),
    "TUM skew over the bound": (lambda d, sc: R.write_tum(d / "tum", sc, R.Flaws(skew_s=0.03)), ["--intrinsics", "INTR"],
                                "skew"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_a_bad_recording_is_refused_naming_what_is_missing_and_writes_nothing(case, scene, tmp_path):
    write, flags, reason = BAD[case]
    (tmp_path / "src").mkdir()
    src = write(tmp_path / "src", scene)
    last = scene.colour_t[-1] - scene.colour_t[0]
    flags = [str(R.write_intrinsics(tmp_path / "i.json", scene)) if f == "INTR" else str(last) if f == "LAST" else f
             for f in flags]
    out_parent = tmp_path / "out"
    out_parent.mkdir()
    rc, rep = capture(src, out_parent / "task", *flags)
    assert rc == 2, rep
    assert rep["status"] == "refused" and rep["message"].startswith(reason + ":"), rep["message"]
    assert list(out_parent.iterdir()) == []          # neither the task nor a temporary folder


def test_several_colour_topics_need_the_flag(scene, tmp_path):
    from rosbags.rosbag2 import Writer
    ts = R.typestore(False)
    rows = R.messages(ts, scene, "tf_camera", R.Flaws(), False)
    rows += [("/camera/infra/image_raw", m, t, msg) for topic, m, t, msg in rows if topic == "/camera/color/image_raw"]
    conns = {}
    with Writer(tmp_path / "r", version=9) as w:
        for topic, mtype, t, m in rows:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, mtype, typestore=ts)
            w.write(conns[topic], int(round(t * 1e9)), ts.serialize_cdr(m, mtype))
    rc, rep = capture(tmp_path / "r", tmp_path / "t")
    assert rc == 2 and rep["message"].startswith("ambiguous_topic:") and "--colour-topic" in rep["message"]
    rc, rep = capture(tmp_path / "r", tmp_path / "t", "--colour-topic", "/camera/color/image_raw")
    assert rc == 0 and rep["topics"]["colour"] == "/camera/color/image_raw", rep


def test_the_recording_is_a_camera_source_in_the_registry(scene, tmp_path):
    from pipeline import registry
    from vehicle.camera.base import CameraSource
    src = R.write_ros1(tmp_path / "r.bag", scene)
    cam = registry.create("camera", "recording", path=str(src))
    try:
        assert isinstance(cam, CameraSource)
        frames = [cam.grab() for _ in range(3)]
        assert [round(p.t_s, 6) for p in cam.poses] == [round(t, 6) for t in scene.pose_t]
    finally:
        cam.close()
    assert [f.seq for f in frames] == [1, 2, 3]
    assert [round(f.t_s, 6) for f in frames] == [round(t, 6) for t in scene.colour_t[:3]]
    for f, c in zip(frames, scene.colours):
        assert np.array_equal(f.color, c)
    T_true = R.T_world_cam(frames[2].t_s - T0)
    assert np.linalg.norm(frames[2].meta["T_world_cam"][:3, 3] - T_true[:3, 3]) < 1e-3
