"""tabletop on rendered RGB-D views with their ground-truth masks: touching objects, a rim with
no depth, a 45-degree view, boxes, and every bad prompt as a status."""
import json

import numpy as np
import pytest

from pipeline.bench.segbench import bbox_prompt, center_click, iou
from pipeline.errors import InputError, Status
from pipeline.geometry import RGBDFrame
from pipeline.segment import SegmentPrompt, get_segmenter, segment_sync
from pipeline.segment.tabletop import segment_tabletop

import cv2


def _iou(res, gt):
    assert res.ok, res.message
    return iou(res.mask, gt)


@pytest.mark.parametrize("obj,other", [("red_box", "blue_can"), ("blue_can", "red_box")])
def test_click_picks_the_touching_object_it_is_on(touching_scene, obj, other):
    s = touching_scene
    assert (cv2.dilate(s.masks[obj].astype(np.uint8), np.ones((5, 5), np.uint8)) > 0)[s.masks[other]].any(), \
        "fixture: the two objects must touch in the image"
    res = segment_tabletop(s.frame, SegmentPrompt(points=[center_click(s.masks[obj])]))
    assert _iou(res, s.masks[obj]) >= 0.9
    assert (res.mask & s.masks[other]).sum() < 0.1 * s.masks[other].sum()   # the click decides
    assert not (res.mask & s.masks["table"]).sum() > 0.02 * res.mask.sum()


def test_box_prompt_gives_the_object_inside(touching_scene):
    s = touching_scene
    res = segment_tabletop(s.frame, SegmentPrompt(box=bbox_prompt(s.masks["blue_can"])))
    assert _iou(res, s.masks["blue_can"]) >= 0.9


def test_two_clicks_give_both_objects(touching_scene):
    s = touching_scene
    both = s.masks["red_box"] | s.masks["blue_can"]
    res = segment_tabletop(s.frame, SegmentPrompt(points=[center_click(s.masks["red_box"]), center_click(s.masks["blue_can"])]))
    assert _iou(res, both) >= 0.9


def test_a_depth_hole_along_the_rim_is_filled_from_colour(touching_scene):
    s = touching_scene
    gt = s.masks["red_box"]
    k = np.ones((7, 7), np.uint8)
    rim = (cv2.dilate(gt.astype(np.uint8), k) > 0) & ~(cv2.erode(gt.astype(np.uint8), k) > 0)
    depth = s.frame.depth_m.copy()
    depth[rim] = 0.0
    assert rim.sum() > 0.25 * gt.sum()
    holed = RGBDFrame(s.frame.color, depth, s.frame.intrinsics, s.frame.T_world_cam)
    res = segment_tabletop(holed, SegmentPrompt(points=[center_click(gt)]))
    assert _iou(res, gt) >= 0.88
    plain = segment_tabletop(holed, SegmentPrompt(points=[center_click(gt)]), _no_refine())
    assert iou(plain.mask, gt) < iou(res.mask, gt)          # the refinement is what recovers the rim


def _no_refine():
    from pipeline.segment.tabletop import TabletopConfig
    return TabletopConfig(refine=False)


def test_without_a_pose_the_largest_plane_gives_up(touching_scene):
    s = touching_scene
    cam_only = RGBDFrame(s.frame.color, s.frame.depth_m, s.frame.intrinsics)   # identity T_world_cam
    res = segment_tabletop(cam_only, SegmentPrompt(points=[center_click(s.masks["red_box"])]))
    assert _iou(res, s.masks["red_box"]) >= 0.9
    assert res.evidence["gravity_prior"] is False


def test_benchmark_object_views_reach_the_target(tiny_views):
    for ob in tiny_views:
        r = segment_tabletop(ob.frame, SegmentPrompt(points=[center_click(ob.mask)]))
        assert _iou(r, ob.mask) >= 0.9


@pytest.fixture(scope="module")
def tiny_views():
    from pipeline.bench.generate import HELD_OBJECTS, GenConfig, held_object_view
    cfg = GenConfig(width=640, height=360)
    return [held_object_view(HELD_OBJECTS[i], np.random.default_rng([3, i]), cfg, cfg.intrinsics()) for i in (0, 1, 4)]


# -- bad prompts: a status and a message, never a traceback
def test_click_outside_the_image(touching_scene):
    r = segment_tabletop(touching_scene.frame, SegmentPrompt(points=[(700.0, 10.0)]))
    assert r.status == Status.BAD_PROMPT and "outside the 640x480 image" in r.message and r.mask is None


def test_click_on_the_table(touching_scene):
    s = touching_scene
    vv, uu = np.nonzero(s.masks["table"])
    i = np.argmin((uu - 320) ** 2 + (vv - 420) ** 2)
    r = segment_tabletop(s.frame, SegmentPrompt(points=[(float(uu[i]), float(vv[i]))]))
    assert r.status == Status.NO_OBJECT and "support surface" in r.message


def test_click_on_a_depth_hole(touching_scene):
    s = touching_scene
    depth = s.frame.depth_m.copy()
    depth[380:440, 300:360] = 0.0
    f = RGBDFrame(s.frame.color, depth, s.frame.intrinsics, s.frame.T_world_cam)
    r = segment_tabletop(f, SegmentPrompt(points=[(330.0, 410.0)]))
    assert r.status == Status.NO_DEPTH and "no depth reading" in r.message


def test_empty_and_outside_boxes(touching_scene):
    with pytest.raises(InputError, match="prompt.box: is empty"):
        SegmentPrompt(box=(100, 100, 100, 200))
    r = segment_tabletop(touching_scene.frame, SegmentPrompt(box=(900, 10, 1000, 50)))
    assert r.status == Status.BAD_PROMPT and "no area inside" in r.message
    s = touching_scene
    r = segment_tabletop(s.frame, SegmentPrompt(box=(20, 400, 120, 470)))      # table only
    assert r.status == Status.NO_OBJECT


def test_a_name_alone_is_refused_with_the_backend_that_reads_names(touching_scene):
    r = segment_tabletop(touching_scene.frame, SegmentPrompt(text="the red box"))
    assert r.status == Status.BAD_PROMPT and "sam-http" in r.message and "sam" in r.message


def test_prompt_validation_names_the_field():
    with pytest.raises(InputError, match="^prompt: needs at least one"):
        SegmentPrompt()
    with pytest.raises(InputError, match=r"prompt.points\[1\]"):
        SegmentPrompt(points=[(1, 2), (float("nan"), 3)])
    with pytest.raises(InputError, match="object.prompt.box"):
        SegmentPrompt.from_json({"box": [1, 2, 3]}, "object.prompt")
    assert SegmentPrompt.from_json({"points": [[3, 4]], "text": " mug "}).to_json() == {"points": [[3.0, 4.0]], "box": None, "text": "mug"}


def test_registry_async_interface_and_json(touching_scene):
    from pipeline.segment import available_segmenters, segmenter_configured
    assert {"tabletop", "sam", "sam-http"} <= set(available_segmenters())
    with pytest.raises(InputError, match="unknown backend 'nope'; available: .*tabletop"):
        get_segmenter("nope")
    with pytest.raises(InputError, match="unknown option"):
        get_segmenter("tabletop", bogus=1)
    assert segmenter_configured("tabletop") == (True, "")
    s = touching_scene
    res = segment_sync(s.frame, SegmentPrompt(points=[center_click(s.masks["red_box"])]), "tabletop", grabcut_iters="2")
    assert res.ok and res.mask.shape == (480, 640) and res.mask.dtype == bool
    doc = json.loads(json.dumps(res.to_json()))
    assert doc["status"] == "ok" and doc["mask_area_px"] == int(res.mask.sum()) and "geometric_mask" not in doc["evidence"]
    assert 0 < doc["score"] <= 1 and doc["timings_ms"]["total"] > 0


def test_mask_overlay_tints_inside_and_outlines(touching_scene):
    from pipeline.segment import mask_overlay
    s = touching_scene
    m = s.masks["red_box"]
    out = mask_overlay(s.frame.color, m)
    assert out.dtype == np.uint8 and out.shape == s.frame.color.shape
    inner = cv2.erode(m.astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
    far = ~(cv2.dilate(m.astype(np.uint8), np.ones((9, 9), np.uint8)) > 0)
    assert np.abs(out[inner].astype(int) - s.frame.color[inner]).sum(1).min() > 0     # tinted
    assert np.array_equal(out[far], s.frame.color[far])                               # untouched
    assert np.array_equal(mask_overlay(s.frame.color, None), s.frame.color)


def test_a_1280x720_view_runs_the_geometry_at_half_resolution_and_answers_at_full():
    from pipeline.bench.generate import HELD_OBJECTS, GenConfig, held_object_view
    cfg = GenConfig()
    ob = held_object_view(HELD_OBJECTS[2], np.random.default_rng([5, 2]), cfg, cfg.intrinsics())
    assert (ob.frame.width, ob.frame.height) == (1280, 720)
    full = segment_tabletop(ob.frame, SegmentPrompt(points=[center_click(ob.mask)]))
    assert _iou(full, ob.mask) >= 0.95
    assert full.mask.shape == full.evidence["geometric_mask"].shape == full.evidence["height_m"].shape == (720, 1280)
    from pipeline.segment.tabletop import TabletopConfig
    ref = segment_tabletop(ob.frame, SegmentPrompt(points=[center_click(ob.mask)]), TabletopConfig(work_max_side=0))
    assert abs(iou(full.mask, ob.mask) - iou(ref.mask, ob.mask)) < 0.01     # same answer as all pixels
