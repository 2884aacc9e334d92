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


def _oblique_table(eye=(-1.6, 0.0, 1.6)):
    """An analytic depth image of the table plane z = 0 seen from eye at ~45 deg, 640x480."""
    intr = CameraIntrinsics(525, 525, 319.5, 239.5, 640, 480)
    T = look_at(eye=eye, target=(0, 0, 0))
    vv, uu = np.mgrid[0:480, 0:640].astype(float)
    rays_cam = np.stack([(uu - intr.cx) / intr.fx, (vv - intr.cy) / intr.fy, np.ones_like(uu)], -1)
    rays_w = rays_cam @ T[:3, :3].T
    t = -T[2, 3] / rays_w[..., 2]                      # camera z = t along a ray with z_cam = 1
    return intr, T, np.where(t > 0, t, 0).astype(np.float32)


def test_a_one_sided_window_on_an_oblique_table_still_grounds_on_the_table():
    """Beside an object (its readings another surface) the window holds table only above the pixel;
    the median depth lies up the slope, 4 mm into the table here. The ray meets the fitted plane."""
    from pipeline.ground import GroundConfig
    intr, T, depth = _oblique_table()
    u, v = 320.0, 240.0
    depth[244:, :] -= 0.3                              # an object's face, 30 cm nearer, just below the pixel
    frame = RGBDFrame(np.zeros((480, 640, 3), np.uint8), depth, intr, T)
    g = ground_pixel(frame, (u, v))
    assert abs(g.p_init_world[2]) < 3e-4
    median = ground_pixel(frame, (u, v), GroundConfig(plane_fit=False))
    assert median.p_init_world[2] < -2e-3              # what the median depth gave: below the table


def test_a_plane_fit_that_cannot_be_trusted_falls_back_to_the_median_depth():
    from pipeline.ground import ray_plane_depth
    intr = CameraIntrinsics(525, 525, 319.5, 239.5, 640, 480)
    p = np.array([[0.0, 0.0, 2.0]] * 5)               # too few readings
    assert ray_plane_depth(p, 319.5, 239.5, intr) is None
    # a plane seen edge-on (it contains the ray): no depth along the ray
    yy, zz = np.meshgrid(np.linspace(-0.05, 0.05, 6), np.linspace(1.9, 2.1, 6))
    edge = np.stack([np.zeros(yy.size), yy.ravel(), zz.ravel()], -1)   # the plane x = 0 holds the optical axis
    assert ray_plane_depth(edge, 319.5, 239.5, intr) is None
    facing = np.stack([yy.ravel(), zz.ravel() - 2.0, np.full(yy.size, 2.0)], -1)   # the plane z = 2 m, facing the camera
    assert ray_plane_depth(facing, 319.5, 239.5, intr) == pytest.approx(2.0)


def test_two_surfaces_the_gap_test_merged_keep_the_median_depth():
    """Readings scattering more about their plane than the sensor's noise allows are two surfaces
    (an object's face beside the table under noise): a plane through both is tilted."""
    from pipeline.ground import ray_plane_depth
    intr = CameraIntrinsics(525, 525, 319.5, 239.5, 640, 480)
    rng = np.random.default_rng(0)
    xy = rng.uniform(-0.03, 0.03, (200, 2))
    z = np.where(xy[:, 1] > 0.01, 2.0 - 0.015, 2.0) + rng.normal(0, 0.001, 200)   # a 1.5 cm step
    p = np.column_stack([xy, z])
    assert ray_plane_depth(p, 319.5, 239.5, intr) is not None            # no sensor: it fits something
    assert ray_plane_depth(p, 319.5, 239.5, intr, max_scatter_m=0.004) is None
