"""tabletop on real RGB-D frames (../shared/data/rgbd-real, read in place): a click on each of a few
objects gives a mask that covers the object and not the table, judged on the depth against a
support plane that this test fits itself (RANSAC on a patch of table the test names). Overlays
are written to build/test-artifacts/segment/ for a person to look at."""
import json
from pathlib import Path

import numpy as np
import open3d as o3d
import pytest

from pipeline.geometry import CameraIntrinsics, RGBDFrame, back_project
from pipeline.segment import SegmentPrompt, draw_prompt, mask_overlay
from pipeline.segment.tabletop import segment_tabletop
from pipeline.task import read_color, read_depth, write_color

ARTIFACTS = Path(__file__).resolve().parents[3] / "build" / "test-artifacts" / "segment"

# (folder, frame, object, click (u, v), a table pixel near it)
CASES = [
    ("ycb-video-posecnn", "000001", "banana", (190, 410), (60, 440)),
    ("ycb-video-posecnn", "000001", "mustard", (360, 370), (540, 440)),   # touches the can and the box
    ("ycb-video-posecnn", "000001", "soup_can", (430, 320), (540, 440)),
    ("ycb-video-posecnn", "000005", "bleach", (175, 200), (70, 330)),    # in front of the Cheez-It box
    ("ycb-video-posecnn", "000005", "drill", (330, 200), (520, 420)),
    ("ycb-video-posecnn", "000003", "spam", (215, 270), (300, 450)),      # touches the soup can
    ("ycb-video-posecnn", "000003", "soup_can", (225, 380), (300, 450)),
]


def _frame(root, folder, fid):
    meta = json.loads((root / folder / "intrinsics.json").read_text())
    intr = CameraIntrinsics(meta["fx"], meta["fy"], meta["cx"], meta["cy"], meta["width"], meta["height"])
    c = read_color(root / folder / "color" / f"{fid}-color.png", "color")
    d = read_depth(root / folder / "depth" / f"{fid}-depth.png", meta["depth_scale"], "depth")
    return RGBDFrame(c, d, intr)


def _heights(frame, plane, vv, uu):
    p = back_project(uu, vv, frame.depth_m[vv, uu], frame.intrinsics)
    return p @ plane[:3] + plane[3]


def _table_plane(frame, at, r=40):
    u, v = at
    sub = frame.depth_m[v - r:v + r, u - r:u + r]
    vv, uu = np.nonzero(sub > 0)
    p = back_project(uu + u - r, vv + v - r, sub[vv, uu], frame.intrinsics)
    o3d.utility.random.seed(0)
    (a, b, c, d), inl = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p)).segment_plane(0.006, 3, 300)
    assert len(inl) > 0.6 * len(p), "the named table patch is not one plane"
    n = np.array([a, b, c, d]) / np.linalg.norm([a, b, c])
    return n if n[3] > 0 else -n     # heights positive towards the camera


@pytest.mark.parametrize("folder,fid,obj,click,table_at", CASES, ids=[f"{c[1]}-{c[2]}" for c in CASES])
def test_click_masks_the_object_above_the_table(rgbd_real, folder, fid, obj, click, table_at):
    f = _frame(rgbd_real, folder, fid)
    prompt = SegmentPrompt(points=[click])
    res = segment_tabletop(f, prompt)
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    pic = draw_prompt(mask_overlay(f.color, res.mask), prompt)
    write_color(ARTIFACTS / f"{fid}-{obj}.png", pic)
    assert res.ok, res.message
    m = res.mask
    assert m[click[1], click[0]]
    assert m.sum() > 1500
    plane = _table_plane(f, table_at)
    vv, uu = np.nonzero(m & (f.depth_m > 0))
    h = _heights(f, plane, vv, uu)
    assert np.median(h) > 0.02                     # the object, not the table
    assert np.mean(h > 0.006) > 0.9                # the mask's points lie above the support plane
    # the plane's points around the object are outside the mask
    ys, xs = np.nonzero(m)
    pad = 30
    y0, y1, x0, x1 = max(0, ys.min() - pad), ys.max() + pad, max(0, xs.min() - pad), xs.max() + pad
    bv, bu = np.nonzero(f.depth_m[y0:y1, x0:x1] > 0)
    bv, bu = bv + y0, bu + x0
    on_plane = np.abs(_heights(f, plane, bv, bu)) < 0.004
    assert on_plane.sum() > 500
    assert m[bv[on_plane], bu[on_plane]].mean() < 0.03
