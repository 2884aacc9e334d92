import numpy as np
import pytest

from pipeline.errors import Status, StageFailure
from pipeline.geometry import CameraIntrinsics, RGBDFrame, look_at
from pipeline.ground import ground_pixel, robust_depth

from .helpers import gt_pixel


def test_ground_truth_pixel_grounds_onto_the_ground_truth_point(sample_task):
    g = ground_pixel(sample_task.scene, gt_pixel(sample_task))
    assert np.linalg.norm(g.p_init_world - sample_task.p_gt_world) < 0.005


def test_depth_hole_at_the_marker_uses_the_surrounding_surface(sample_task):
    scene = sample_task.scene
    u, v = gt_pixel(sample_task)
    depth = scene.depth_m.copy()
    depth[int(v) - 4:int(v) + 5, int(u) - 4:int(u) + 5] = 0.0   # a 9x9 hole right under the marker
    holed = RGBDFrame(scene.color, depth, scene.intrinsics, scene.T_world_cam)
    g = ground_pixel(holed, (u, v))
    assert np.linalg.norm(g.p_init_world - sample_task.p_gt_world) < 0.01


def test_no_depth_anywhere_near_the_marker_is_no_depth(sample_task):
    scene = sample_task.scene
    depth = scene.depth_m.copy()
    depth[100:300, 100:300] = 0.0
    with pytest.raises(StageFailure) as e:
        ground_pixel(RGBDFrame(scene.color, depth, scene.intrinsics, scene.T_world_cam), (200, 200))
    assert e.value.status == Status.NO_DEPTH


def test_flying_pixels_at_an_edge_do_not_mix_surfaces():
    # left half at 1.0 m, right half at 2.0 m, a column of flying pixels in between at 1.5 m
    d = np.ones((60, 60), np.float32)
    d[:, 30:] = 2.0
    d[:, 29:31] = 1.5
    for u, expect in ((27, 1.0), (33, 2.0)):
        depth, n, _ = robust_depth(d, u, 30)
        assert depth == pytest.approx(expect)
    depth, _, _ = robust_depth(d, 29.6, 30)   # on the flying pixels themselves: a real surface wins
    assert depth in (pytest.approx(1.0), pytest.approx(2.0), pytest.approx(1.5))


def test_grounding_respects_the_camera_pose():
    intr = CameraIntrinsics(500, 500, 319.5, 239.5, 640, 480)
    T = look_at(eye=(0, 0, 3.0), target=(0, 0, 0), up=(0, 1, 0))   # straight down
    frame = RGBDFrame(np.zeros((480, 640, 3), np.uint8), np.full((480, 640), 3.0, np.float32), intr, T)
    g = ground_pixel(frame, (319.5, 239.5))
    np.testing.assert_allclose(g.p_init_world, [0, 0, 0], atol=1e-6)
    g2 = ground_pixel(frame, (319.5 + 100, 239.5))
    assert g2.p_init_world[2] == pytest.approx(0.0, abs=1e-6)
    assert np.hypot(*g2.p_init_world[:2]) == pytest.approx(100 * 3.0 / 500, abs=1e-6)
