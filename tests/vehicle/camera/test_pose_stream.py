"""The frame -> scene step: body pose interpolation at the image's time (position linear, attitude
slerp), each refusal with its reason, the ODOMETRY conventions, and T_world_cam = T_world_body @ T_body_cam."""
import numpy as np
import pytest

from pipeline.geometry import CameraIntrinsics, RGBDFrame
from pipeline.pose_stream import (PoseLookupError, PoseSample, body_pose_at, matrix_to_quat, quat_to_matrix,
                                  rotation_angle_deg, slerp)
from vehicle.camera.base import CameraError, CameraFrame
from vehicle.camera.pose_buffer import PoseBuffer, odometry_to_sample
from vehicle.camera.scene import frame_to_scene


def q_yaw(deg):
    a = np.radians(deg) / 2
    return np.array([np.cos(a), 0.0, 0.0, np.sin(a)])


def stream(n=5, dt=0.02, v=(0.5, 0.0, 0.0), yaw_rate_deg_s=90.0, t0=10.0, resets=None):
    return [PoseSample(t0 + i * dt, np.array(v) * i * dt + [0, 0, 2.0], q_yaw(yaw_rate_deg_s * i * dt),
                       0 if resets is None else resets[i]) for i in range(n)]


def test_position_is_linear_and_attitude_slerped_between_the_bracketing_poses():
    s = stream()
    lk = body_pose_at(s, 10.03, max_pose_age_s=0.05)      # midway between samples 1 and 2
    assert (lk.t_before_s, lk.t_after_s, lk.held_s) == (10.02, 10.04, 0.0)
    np.testing.assert_allclose(lk.T_world_body[:3, 3], [0.015, 0.0, 2.0], atol=1e-12)
    np.testing.assert_allclose(lk.T_world_body[:3, :3], quat_to_matrix(q_yaw(2.7)), atol=1e-12)
    # at a sample: that sample exactly
    np.testing.assert_allclose(body_pose_at(s, 10.04, 0.05).T_world_body, s[2].T_world_body(), atol=1e-12)
    np.testing.assert_allclose(body_pose_at(s, s[-1].t_s, 0.05).T_world_body, s[-1].T_world_body(), atol=1e-12)


def test_slerp_takes_the_short_way_and_quaternion_round_trips():
    q0, q1 = q_yaw(170.0), -q_yaw(-170.0)  # same rotation as q_yaw(190): 20 deg apart the short way
    mid = slerp(q0, q1, 0.5)
    assert rotation_angle_deg(quat_to_matrix(mid), quat_to_matrix(q_yaw(180.0))) < 1e-6
    rng = np.random.default_rng(1)
    for _ in range(50):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        q2 = matrix_to_quat(quat_to_matrix(q))
        assert min(np.abs(q2 - q).max(), np.abs(q2 + q).max()) < 1e-9


def test_a_frame_newer_than_the_newest_pose_is_held_within_the_bound_and_refused_beyond_it():
    s = stream()
    lk = body_pose_at(s, s[-1].t_s + 0.03, max_pose_age_s=0.05)
    assert lk.held_s == pytest.approx(0.03)
    np.testing.assert_allclose(lk.T_world_body, s[-1].T_world_body())
    with pytest.raises(PoseLookupError) as e:
        body_pose_at(s, s[-1].t_s + 0.2, max_pose_age_s=0.05)
    assert e.value.reason == "pose_stale" and "200 ms older than the frame" in str(e.value)


def test_a_frame_before_the_stream_or_with_no_stream_is_outside_it():
    with pytest.raises(PoseLookupError) as e:
        body_pose_at(stream(), 9.9, 0.05)
    assert e.value.reason == "outside_stream" and "older than the oldest pose" in str(e.value)
    with pytest.raises(PoseLookupError) as e:
        body_pose_at([], 9.9, 0.05)
    assert e.value.reason == "outside_stream" and "no pose received" in str(e.value)


def test_an_estimator_reset_between_the_bracketing_poses_refuses_but_not_elsewhere():
    s = stream(resets=[0, 0, 1, 1, 1])
    with pytest.raises(PoseLookupError) as e:
        body_pose_at(s, 10.03, 0.05)
    assert e.value.reason == "estimator_reset" and "0 -> 1" in str(e.value)
    body_pose_at(s, 10.05, 0.05)  # both bracketing poses after the reset: fine
    body_pose_at(s, 10.01, 0.05)  # both before it: fine


def test_odometry_frd_in_ned_becomes_flu_in_world():
    # level, yaw 0: body forward = north = world +y; body left = west = world -x; body up = world up
    f = {"time_usec": 2_500_000, "x": 1.0, "y": 2.0, "z": -3.0, "q": [1.0, 0.0, 0.0, 0.0], "reset_counter": 4}
    s = odometry_to_sample(f)
    assert s.t_s == 2.5 and s.reset_counter == 4
    np.testing.assert_allclose(s.p_world, [2.0, 1.0, 3.0])
    R = quat_to_matrix(s.q_world_body)
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(R @ [0, 1, 0], [-1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(R @ [0, 0, 1], [0, 0, 1], atol=1e-12)
    # yawed 90 deg to the east (NED yaw is clockwise seen from above): forward = world +x
    c = np.cos(np.pi / 4)
    R = quat_to_matrix(odometry_to_sample({**f, "q": [c, 0.0, 0.0, c]}).q_world_body)
    np.testing.assert_allclose(R @ [1, 0, 0], [1, 0, 0], atol=1e-12)


def test_the_buffer_keeps_order_drops_duplicates_and_trims_history():
    b = PoseBuffer(history_s=0.05)
    for s in stream(n=6):
        b.add(s)
    b.add(stream(n=6)[2])  # a late duplicate is ignored
    ts = [s.t_s for s in b.samples()]
    assert ts == sorted(ts) and ts[0] >= 10.05 - 1e-9 and ts[-1] == pytest.approx(10.1)
    assert b.wait_covering(11.0, timeout_s=0.01)[-1].t_s == pytest.approx(10.1)  # timed out: as is


def _frame(t_s):
    intr = CameraIntrinsics(100.0, 100.0, 31.5, 23.5, 64, 48)
    return CameraFrame(np.zeros((48, 64, 3), np.uint8), np.full((48, 64), 2.0, np.float32), intr, t_s, 7, "test")


def test_frame_to_scene_composes_the_interpolated_body_pose_with_the_extrinsics():
    T_body_cam = np.eye(4)
    T_body_cam[:3, :3] = quat_to_matrix(matrix_to_quat(np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], float)))
    T_body_cam[:3, 3] = (0.1, 0.0, -0.05)
    s = stream()
    sc = frame_to_scene(_frame(10.03), s, T_body_cam)
    assert isinstance(sc.frame, RGBDFrame) and sc.source == "test" and sc.t_s == 10.03
    np.testing.assert_allclose(sc.frame.T_world_cam, body_pose_at(s, 10.03, 0.05).T_world_body @ T_body_cam)
    with pytest.raises(PoseLookupError):
        frame_to_scene(_frame(10.5), s, T_body_cam)


def test_a_frame_whose_intrinsics_do_not_fit_its_image_is_refused():
    intr = CameraIntrinsics(100.0, 100.0, 31.5, 23.5, 64, 48)
    with pytest.raises(CameraError, match="intrinsics are for 64x48"):
        CameraFrame(np.zeros((40, 64, 3), np.uint8), np.ones((40, 64), np.float32), intr, 0.0)


def test_the_sim_camera_is_built_from_the_registry_and_says_what_to_do_when_absent():
    import socket

    import vehicle.camera  # noqa: F401 - registers the cameras
    from pipeline import registry
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]   # bound, not listening: nobody there
        with pytest.raises(CameraError, match="start the sim with --camera"):
            registry.create("camera", "sim", port=str(port), connect_timeout_s="0.5")
