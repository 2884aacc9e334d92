"""Live sources of `aermani-place capture`: the simulated camera end to end (the sim over real UDP,
its ODOMETRY placing the frame), the RealSense conversions on arrays and its refusal without a
device (pyrealsense2 for real; a device test skips with the reason), ZED skipped with its reason."""
import contextlib
import io
import json

import numpy as np
import pytest

from cli import main
from pipeline.pose_stream import rotation_angle_deg
from vehicle.camera.base import CameraError
from vehicle.camera.realsense import colour_to_rgb, depth_z16_to_m, rs_intrinsics, to_camera_frame

pytestmark = pytest.mark.timeout(60)


def capture(*argv) -> tuple[int, dict]:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["capture", *map(str, argv), "--json"])
    return rc, json.loads(buf.getvalue().strip().splitlines()[-1])


def test_realsense_conversions_on_arrays():
    z16 = np.array([[0, 1000], [65535, 250]], np.uint16)
    d = depth_z16_to_m(z16, 0.001)
    assert d.dtype == np.float32 and d[0, 0] == 0 and d[0, 1] == pytest.approx(1.0) and d[1, 0] == pytest.approx(65.535)
    bgr = np.zeros((2, 2, 3), np.uint8)
    bgr[..., 0] = 200                                      # blue in BGR
    assert (colour_to_rgb(bgr, "bgr8")[..., 2] == 200).all() and (colour_to_rgb(bgr, "rgb8")[..., 0] == 200).all()
    K = rs_intrinsics(2, 2, 1.5, 1.6, 1.0, 0.9)
    f = to_camera_frame(bgr, "bgr8", z16, 0.001, K, 12345.5, 7, "123")
    assert f.t_s == pytest.approx(12.3455) and f.seq == 7 and f.source == "realsense:123" and f.intrinsics == K
    with pytest.raises(CameraError, match="depth scale"):
        depth_z16_to_m(z16, 0.0)
    with pytest.raises(CameraError, match="yuyv"):
        colour_to_rgb(bgr, "yuyv")


def test_realsense_without_a_device_is_refused_and_writes_nothing(tmp_path):
    rs = pytest.importorskip("pyrealsense2")
    if len(rs.context().query_devices()):
        pytest.skip("a RealSense is connected: this checks the refusal without one")
    rc, rep = capture("realsense", "--out", tmp_path / "t")
    assert rc == 2 and "no RealSense device is connected" in rep["message"]
    assert list(tmp_path.iterdir()) == []


def test_realsense_device_frame():
    rs = pytest.importorskip("pyrealsense2")
    if not len(rs.context().query_devices()):
        pytest.skip("no RealSense device connected to this machine (needs the hardware)")
    from vehicle.camera.realsense import RealSenseCamera
    cam = RealSenseCamera()
    try:
        f = cam.grab(5.0)
    finally:
        cam.close()
    assert f.depth_m.shape == f.color.shape[:2] and f.t_s > 0


def test_zed():
    pytest.importorskip("pyzed.sl", reason="the ZED SDK's pyzed is not installed here (it ships with the SDK, not PyPI)")


def test_sim_without_its_port_or_its_camera_is_refused(tmp_path):
    rc, rep = capture("sim", "--out", tmp_path / "t")
    assert rc == 2 and "--sim-port" in rep["message"]
    rc, rep = capture("sim", "--sim-port", 1, "--out", tmp_path / "t")
    assert rc == 2 and "no simulated camera" in rep["message"]
    assert list(tmp_path.iterdir()) == []


def test_sim_capture_places_the_frame_with_the_vehicles_pose_stream(sim_factory, tmp_path):
    sim = sim_factory("--start", "hover", "--camera")
    ev = sim.event("camera")
    T_body_cam = np.asarray(ev["T_body_cam"])
    prof = tmp_path / "sim-cam.toml"
    prof.write_text(f'name = "sim-cam"\nsimulated = true\n[connection]\nurl = "udpin://127.0.0.1:{sim.port}"\n'
                    f'[camera]\nid = "sim"\nT_body_cam = {json.dumps(T_body_cam.tolist())}\n')
    out = tmp_path / "t"
    rc, rep = capture("sim", "--sim-port", ev["port"], "--profile", prof, "--out", out)
    assert rc == 0, rep
    doc = json.loads((out / "task.json").read_text())
    from pipeline.task import load_task
    task = load_task(out)
    assert task.scene.depth_m.shape == (task.scene.intrinsics.height, task.scene.intrinsics.width)
    assert rep["pose_frame"] == "body" and rep["topics"]["pose"].startswith("ODOMETRY")
    # hovering level, facing north (world y, the sim's start): the camera turned by the extrinsics only
    T = np.asarray(doc["scene"]["T_world_cam"])
    R_world_body = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    assert rotation_angle_deg(T[:3, :3], R_world_body @ T_body_cam[:3, :3]) < 1.0
    assert rep["pose_lookup"]["held_s"] <= 0.05
