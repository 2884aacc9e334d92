import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.geometry import (CameraIntrinsics, RGBDFrame, back_project, invert_pose, look_at, project,
                               project_world, transform_points, validate_pose)


def _pose(rx, ry, rz, t):
    def R(axis, a):
        c, s = np.cos(a), np.sin(a)
        i, j = [(1, 2), (0, 2), (0, 1)][axis]
        M = np.eye(3)
        M[i, i], M[i, j], M[j, i], M[j, j] = c, -s, s, c
        return M
    T = np.eye(4)
    T[:3, :3] = R(0, rx) @ R(1, ry) @ R(2, rz)
    T[:3, 3] = t
    return T


def test_back_project_then_project_round_trip_with_nontrivial_pose():
    intr = CameraIntrinsics(fx=612.3, fy=611.9, cx=318.7, cy=242.1, width=640, height=480)
    T_world_cam = _pose(0.7, -0.3, 2.1, [1.2, -0.4, 1.9])
    rng = np.random.default_rng(0)
    u, v = rng.uniform(0, 639, 50), rng.uniform(0, 479, 50)
    d = rng.uniform(0.5, 4.0, 50)
    p_world = transform_points(T_world_cam, back_project(u, v, d, intr))
    uv, z = project_world(p_world, intr, T_world_cam)
    np.testing.assert_allclose(uv[:, 0], u, atol=1e-6)
    np.testing.assert_allclose(uv[:, 1], v, atol=1e-6)
    np.testing.assert_allclose(z, d, atol=1e-9)
    # the world point is really elsewhere than the camera-frame one (the pose is not identity)
    assert np.linalg.norm(p_world - back_project(u, v, d, intr), axis=1).min() > 0.5


def test_principal_point_back_projects_onto_optical_axis():
    intr = CameraIntrinsics(500, 500, 320, 240, 640, 480)
    T = look_at(eye=(0, 0, 2), target=(1, 0, 0))
    p = transform_points(T, back_project(320, 240, 1.0, intr))[0]
    expected = np.array([0, 0, 2]) + np.array([1, 0, -2]) / np.sqrt(5)
    np.testing.assert_allclose(p, expected, atol=1e-9)


def test_invert_pose_composes_to_identity():
    T = _pose(0.1, 0.2, 0.3, [1, 2, 3])
    np.testing.assert_allclose(T @ invert_pose(T), np.eye(4), atol=1e-12)


def test_look_at_gives_opencv_frame_looking_at_target():
    T = look_at(eye=(0.5, 0.2, 1.8), target=(1.6, 0.0, 0.75))
    validate_pose(T)
    uv, z = project(transform_points(invert_pose(T), np.array([[1.6, 0.0, 0.75]])), CameraIntrinsics(500, 500, 320, 240, 640, 480))
    np.testing.assert_allclose(uv[0], [320, 240], atol=1e-6)
    assert z[0] > 0


@pytest.mark.parametrize("T, needle", [
    (np.eye(3), "4x4"),
    (np.diag([2.0, 1, 1, 1]), "orthonormal"),
    (np.diag([1.0, 1, -1, 1]), "orthonormal"),   # reflection: det -1
    (np.vstack([np.eye(4)[:3], [0, 0, 1, 1]]), "last row"),
    (np.full((4, 4), np.nan), "NaN"),
])
def test_non_se3_pose_is_rejected_with_a_clear_message(T, needle):
    with pytest.raises(InputError) as e:
        validate_pose(T, "scene.T_world_cam")
    assert e.value.field == "scene.T_world_cam"
    assert needle in str(e.value)


def test_intrinsics_inconsistent_with_image_are_rejected():
    with pytest.raises(InputError, match="another resolution"):
        CameraIntrinsics(500, 500, cx=960, cy=540, width=640, height=480)   # K of a 1920x1080 camera
    intr = CameraIntrinsics(500, 500, 320, 240, 640, 480)
    with pytest.raises(InputError, match="are for 640x480 but the image is 320x240"):
        RGBDFrame(np.zeros((240, 320, 3), np.uint8), np.ones((240, 320), np.float32), intr)
    with pytest.raises(InputError, match="positive"):
        CameraIntrinsics(-5, 500, 320, 240, 640, 480)


def test_frame_validation_names_the_problem():
    intr = CameraIntrinsics(500, 500, 320, 240, 640, 480)
    color = np.zeros((480, 640, 3), np.uint8)
    with pytest.raises(InputError, match="does not match color"):
        RGBDFrame(color, np.ones((480, 639), np.float32), intr, name="scene")
    with pytest.raises(InputError, match="no valid reading"):
        RGBDFrame(color, np.zeros((480, 640), np.float32), intr, name="scene")
    with pytest.raises(InputError, match="uint8"):
        RGBDFrame(color.astype(np.float32), np.ones((480, 640), np.float32), intr)
    with pytest.raises(InputError, match="depth_scale is probably wrong"):
        RGBDFrame(color, np.full((480, 640), 5000.0, np.float32), intr)
