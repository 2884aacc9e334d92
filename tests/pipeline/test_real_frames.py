"""The pipeline on real RGB-D frames (read from ../shared/data/rgbd-real, never copied here)."""
import json

import numpy as np
import pytest

from pipeline.geometry import CameraIntrinsics, RGBDFrame, look_at
from pipeline.ground import ground_pixel
from pipeline.localize.marker import detect_marker
from pipeline.place import place
from pipeline.scene_model import build_scene_model
from pipeline.task import read_color, read_depth

from .helpers import draw_dot, jpeg


def _frame(root, folder, color, depth):
    meta = json.loads((root / folder / "intrinsics.json").read_text())
    intr = CameraIntrinsics(meta["fx"], meta["fy"], meta["cx"], meta["cy"], meta["width"], meta["height"])
    c = read_color(root / folder / "color" / color, "color")
    d = read_depth(root / folder / "depth" / depth, meta["depth_scale"], "depth")
    return RGBDFrame(c, d, intr)  # camera frame == world frame until we give it a pose


def _table_pose(frame):
    """T_world_cam that makes the dominant plane (the table) horizontal: z up, its height ~0."""
    import open3d as o3d
    from pipeline.geometry import depth_to_points_cam
    p, _ = depth_to_points_cam(frame.depth_m, frame.intrinsics, stride=4)
    p = p[p[:, 2] < 1.6]
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p))
    o3d.utility.random.seed(0)
    (a, b, c, d), _ = pc.segment_plane(distance_threshold=0.01, ransac_n=3, num_iterations=300)
    n = np.array([a, b, c])
    if n @ np.array([0, -1, 0]) < 0:  # the table normal points up in the image (towards -y_cam)
        n, d = -n, -d
    z = n / np.linalg.norm(n)
    x = np.cross([0, 0, 1.0], z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R_cam_world = np.stack([x, y, z], axis=1)
    T = np.eye(4)
    T[:3, :3] = R_cam_world.T
    T[:3, 3] = -R_cam_world.T @ (-d * z)      # plane point closest to the camera maps to z=0
    return T


def test_marker_on_a_real_frame_survives_jpeg_and_resize(rgbd_real):
    import cv2
    f = _frame(rgbd_real, "ycb-video-posecnn", "000003-color.png", "000003-depth.png")
    edited = cv2.resize(jpeg(draw_dot(f.color, 400, 300, r=7), 75), (1184, 864))
    det = detect_marker(f.color, edited)
    assert det.status.value == "ok", det.message
    assert np.hypot(det.pixel[0] - 400, det.pixel[1] - 300) < 2


def test_real_desk_frame_grounds_and_places_on_the_desk_plane(rgbd_real):
    f = _frame(rgbd_real, "tum-fr2-desk-slambook", "1.png", "1.png")
    T = _table_pose(f)
    f = RGBDFrame(f.color, f.depth_m, f.intrinsics, T)
    # a desk pixel in front of the keyboard (lower middle of the image)
    g = ground_pixel(f, (330, 400))
    assert abs(g.p_init_world[2]) < 0.03                        # on the fitted desk plane
    hm = build_scene_model(f)
    res = place(f, None, pixel=(330, 400), scene_model=hm,
                start_p_world=g.p_init_world + [0, 0, 1.5])
    assert res.ok, res.message
    assert abs(res.p_star_world[2] - g.p_init_world[2]) < 0.03
    assert np.hypot(*(res.p_star_world[:2] - g.p_init_world[:2])) < 0.10
