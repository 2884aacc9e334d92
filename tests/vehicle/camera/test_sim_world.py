"""The simulated camera's world, in-process: a rendered frame's depth is the scene geometry (the
sample table top at its depth, with and without the stereo sensor model), and what the vehicle
releases comes to rest on the table, stays in the world and shows in the next frame."""
import numpy as np
import pytest

from pipeline.bench.noise import StereoNoiseModel
from pipeline.bench.sample import TABLE_Z
from pipeline.geometry import CameraIntrinsics, look_at, project_world
from vehicle.camera.wire import encode_frame, read_frame
from vehicle.sim.camera import SimCameraRig, SimWorld, default_T_body_cam, render_fast, world_parts

INTR = CameraIntrinsics(fx=576.0, fy=576.0, cx=319.5, cy=239.5, width=640, height=480)


def rig_at(world, T_world_body, noise=None, T_body_cam=None):
    return SimCameraRig(world, lambda: (1.25, T_world_body), np.eye(4) if T_body_cam is None else T_body_cam,
                        INTR, StereoNoiseModel.none() if noise is None else noise)


def down_camera(xy=(1.4, 0.0), z=1.95):
    # straight down over the table's open part (away from the bins), image x along world x
    return look_at((xy[0], xy[1], z), (xy[0], xy[1], 0.0), up=(0.0, 1.0, 0.0))


@pytest.fixture(scope="module")
def world():
    return SimWorld(world_parts("sample"))


def test_the_table_top_is_at_its_depth(world):
    T = down_camera()
    f = rig_at(world, T).capture()
    c = f.depth_m[230:250, 310:330]
    np.testing.assert_allclose(c, 1.95 - TABLE_Z, atol=1e-4)        # clean render: exact geometry
    assert f.t_s == 1.25 and f.seq == 1 and f.source == "sim"
    np.testing.assert_allclose(f.meta["truth"]["T_world_cam"], T, atol=1e-6)
    fn = rig_at(world, T, noise=StereoNoiseModel()).capture()         # the sensor model: noisy, still there
    c = fn.depth_m[220:260, 300:340]
    c = c[c > 0]
    sigma = StereoNoiseModel().sigma_z_m(1.2, INTR.fx)
    assert abs(np.median(c) - 1.2) < 3 * sigma and 0.2 * sigma < c.std() < 5 * sigma
    assert (fn.depth_m == 0).mean() > (f.depth_m == 0).mean()       # holes (dropouts, edges)


def test_the_default_camera_sees_the_table_from_the_hover_pose(world):
    T_world_body = np.eye(4)
    T_world_body[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]       # yaw 0 in NED: body forward = north = +y
    T_world_body[:3, 3] = (0.0, 0.0, 2.35)
    f = rig_at(world, T_world_body, T_body_cam=default_T_body_cam()).capture()
    T_world_cam = T_world_body @ default_T_body_cam()
    uv, z = project_world(np.array([[1.4, 0.0, TABLE_Z]]), INTR, T_world_cam)
    u, v = np.round(uv[0]).astype(int)
    assert 0 <= u < 640 and 0 <= v < 480
    assert f.depth_m[v, u] == pytest.approx(z[0], abs=2e-3)


def test_a_released_object_rests_on_the_table_and_is_in_the_next_frame():
    from vehicle.sim.config import SimConfig
    from vehicle.sim.vehicle_sim import SimVehicle
    world = SimWorld(world_parts("sample"))
    events = []
    sim = SimVehicle(SimConfig(port=9, start="hover"), world=world, on_event=events.append)
    try:
        sim.body.place([0.0, 1.4, -1.3], on_ground=False)   # gripper over the table at (1.4, 0.0, 0.95)
        rig = rig_at(world, down_camera())
        before = rig.capture()
        sim.cmd_gripper(1, 0)  # GRIPPER_ACTION_RELEASE
        rest = next(e for e in events if e["event"] == "released")["rest_p_world"]
        part = world.parts[-1]
        assert part.name == "placed1"
        lo, hi = np.asarray(part.mesh.get_min_bound()), np.asarray(part.mesh.get_max_bound())
        assert lo[2] == pytest.approx(TABLE_Z, abs=0.011) and hi[2] - lo[2] == pytest.approx(0.035)
        after = rig.capture()
        uv, z = project_world(np.array([[1.4, 0.0, hi[2]]]), INTR, down_camera())
        u, v = np.round(uv[0]).astype(int)
        assert before.depth_m[v, u] == pytest.approx(1.95 - TABLE_Z, abs=1e-3)
        assert after.depth_m[v, u] == pytest.approx(z[0], abs=1e-3)        # the box top, 3.5 cm nearer
        assert (np.abs(after.depth_m - before.depth_m) > 0.02).sum() > 500  # a box's worth of pixels
        assert sim.ground.height_at(1.4, 0.0) == pytest.approx(hi[2], abs=1e-3)  # the next drop lands on it
        np.testing.assert_allclose(rest, [1.4, 0.0, lo[2]], atol=1e-4)
    finally:
        sim.close()


def test_a_frame_crosses_the_wire_unchanged(world):
    import socket
    import threading
    f = rig_at(world, down_camera(), noise=StereoNoiseModel()).capture()
    a, b = socket.socketpair()
    with a, b:
        t = threading.Thread(target=a.sendall, args=(encode_frame(f),))  # 2 MB: more than the socket buffer
        t.start()
        g = read_frame(b)
        t.join()
    assert np.array_equal(g.color, f.color) and np.array_equal(g.depth_m, f.depth_m)
    assert (g.t_s, g.seq, g.intrinsics, g.source) == (f.t_s, f.seq, f.intrinsics, f.source)
    assert g.meta == f.meta


def test_the_cameras_fast_path_renders_what_the_bench_renderer_renders(world):
    T = look_at((0.3, -0.4, 2.2), (1.6, 0.1, TABLE_Z))   # table, both bins, textured floor
    ref = world.renderer().render(INTR, T)
    color, depth = render_fast(world.renderer(), INTR, T)
    np.testing.assert_allclose(depth, ref.depth_m, atol=1e-4)
    assert np.abs(color.astype(int) - ref.color.astype(int)).max() <= 1


def test_a_second_object_follows_the_first_and_lands_on_it():
    from vehicle.sim.config import SimConfig
    from vehicle.sim.vehicle_sim import SimVehicle
    world = SimWorld(world_parts("sample"))
    events = []
    sim = SimVehicle(SimConfig(port=9, start="hover"), world=world, on_event=events.append)
    try:
        sim.body.place([0.0, 1.4, -1.3], on_ground=False)
        sim.cmd_gripper(1, 0)   # release: onto the table
        sim.cmd_gripper(1, 0)   # released again with nothing held: nothing more falls
        sim.cmd_gripper(1, 1)   # grab: the next object is held
        sim.cmd_gripper(1, 0)   # released over the first: lands on its top
        rel = [e for e in events if e["event"] == "released"]
        assert [e["event"] for e in events].count("grabbed") == 1 and len(rel) == 2
        assert [p.name for p in world.parts[-2:]] == ["placed1", "placed2"]
        assert rel[1]["rest_p_world"][2] == pytest.approx(rel[0]["rest_p_world"][2] + 0.035, abs=1e-3)
    finally:
        sim.close()


def test_the_pipeline_runs_on_a_captured_scene(world):
    """frame -> scene -> the pipeline's scene model: the sample table top is where it is."""
    from pipeline.pose_stream import PoseSample, matrix_to_quat
    from pipeline.scene_model import build_scene_model
    from vehicle.camera.scene import frame_to_scene
    T_world_body = np.eye(4)
    T_world_body[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    T_world_body[:3, 3] = (0.0, 0.0, 2.35)
    frame = rig_at(world, T_world_body, noise=StereoNoiseModel(), T_body_cam=default_T_body_cam()).capture()
    q = matrix_to_quat(T_world_body[:3, :3])
    poses = [PoseSample(frame.t_s - 0.01, T_world_body[:3, 3], q), PoseSample(frame.t_s + 0.01, T_world_body[:3, 3], q)]
    hm = build_scene_model(frame_to_scene(frame, poses, default_T_body_cam()).frame)
    # the map keeps the highest reading per 1 cm cell: with ~4 mm range noise at 2.3 m it reads a little high
    assert hm.height_at(1.35, 0.0) == pytest.approx(TABLE_Z, abs=0.015)
