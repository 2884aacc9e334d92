"""Refinement over yaw (issue #23): long objects turned to fit narrow trays, slots and gaps, judged by
python-fcl on the generated scenes' true meshes at the refined, turned pose."""
from dataclasses import replace

import numpy as np
import pytest

from pipeline.bench.generate import generate_task
from pipeline.bench.generate.orientation import axis_allowed
from pipeline.errors import StageFailure
from pipeline.ground import ground_pixel
from pipeline.objects import ObjectGeometry, object_geometry
from pipeline.refine import RefineConfig, refine
from pipeline.refine_yaw import _hull_rel, _period_deg, refine_with_yaw, yaw_preference
from pipeline.scene_model import build_scene_model

from pipeline.bench.fcl_judge import object_collides, scene_objects

from .helpers import gt_pixel

YAW_OFF = replace(RefineConfig(), yaw=False)


@pytest.fixture(scope="module", params=[101, 107, 111], ids=["tray", "slot", "between"])
def corridor(request):
    parts = []
    task = generate_task(request.param, 0, "orientation", parts_out=parts)
    g = ground_pixel(task.scene, gt_pixel(task))
    return task, g, object_geometry(task.object), build_scene_model(task.scene), scene_objects(parts)


def _size(task):
    return task.ground_truth["object_size_m"]


def test_long_object_is_turned_to_fit_at_the_marker(corridor):
    task, g, og, hm, objs = corridor
    region = task.ground_truth["region"]
    r = refine_with_yaw(og, g.p_init_world, hm, noise_m=g.noise_m, instruction=task.instruction)
    assert not r.searched and np.hypot(*r.offset_m[:2]) < 0.005          # at the marker...
    assert r.yaw_reason in ("turned_to_fit", "aligned_with_container") and abs(r.turn_deg) > 30   # ...turned
    assert r.yaw_deg == pytest.approx((90.0 + r.turn_deg + 180) % 360 - 180)
    assert axis_allowed(r.turn_deg, region["allowed_axis_deg"])         # the held long axis is world x
    assert not object_collides(objs, "box", _size(task), r.p_star_world, r.turn_deg)
    # the task needs the turn: the object at its held yaw collides there
    assert object_collides(objs, "box", _size(task), r.p_star_world, 0.0)
    # the object's cloud comes turned with it
    d = r.p_object_world[:, :2] - r.p_star_world[:2]
    axis = np.degrees(np.arctan2(*np.linalg.svd(d - d.mean(0))[2][0][::-1])) % 180
    assert axis_allowed(axis, region["allowed_axis_deg"])


def test_yaw_off_is_the_translation_only_refinement(corridor):
    task, g, og, hm, _ = corridor
    try:
        r = refine_with_yaw(og, g.p_init_world, hm, YAW_OFF, noise_m=g.noise_m)
    except StageFailure as e:
        with pytest.raises(StageFailure) as e2:
            refine(og, g.p_init_world, hm, YAW_OFF, noise_m=g.noise_m)
        assert e2.value.message == e.message
        return
    r0 = refine(og, g.p_init_world, hm, YAW_OFF, noise_m=g.noise_m)
    assert r.yaw_deg is None and r.message == r0.message
    np.testing.assert_array_equal(r.p_star_world, r0.p_star_world)
    assert np.linalg.norm(r.p_star_world - task.p_gt_world) > 0.05     # not where it was told to go


def test_no_turning_in_the_instruction_keeps_the_held_yaw(corridor):
    task, g, og, hm, _ = corridor
    try:
        r = refine_with_yaw(og, g.p_init_world, hm, noise_m=g.noise_m, instruction="put it there without turning it")
    except StageFailure:
        return   # does not fit anywhere near at the held yaw
    assert r.turn_deg == 0.0 and r.yaw_reason == "kept" and r.searched


def test_marker_near_the_corridor_end_turns_and_moves(corridor):
    """At the corridor's end the turned object hits the end (or leaves the rails): the nearest
    collision-free spot over all yaws is along the corridor, turned."""
    task, g, og, hm, objs = corridor
    t = task.ground_truth["target"]
    if t["kind"] != "tray":
        pytest.skip("only a tray has an end wall")
    u = np.array([np.cos(np.radians(t["axis_deg"])), np.sin(np.radians(t["axis_deg"])), 0.0])
    p_end = task.p_gt_world + u * (t["run_m"] / 2 - 0.04)
    g2 = ground_pixel(task.scene, gt_pixel(task, p_end))
    r = refine_with_yaw(og, g2.p_init_world, hm, noise_m=g2.noise_m)
    assert r.searched and r.yaw_reason == "turned_and_moved"
    assert not object_collides(objs, "box", _size(task), r.p_star_world, r.turn_deg)


def test_held_yaw_is_kept_where_the_object_fits(sample_task):
    og, hm = object_geometry(sample_task.object), build_scene_model(sample_task.scene)
    p_init = ground_pixel(sample_task.scene, gt_pixel(sample_task, [1.55, 0.28, 0.762])).p_init_world
    r, r0 = refine_with_yaw(og, p_init, hm), refine(og, p_init, hm)
    assert (r.yaw_deg, r.turn_deg, r.yaw_reason) == (90.0, 0.0, "held")
    np.testing.assert_array_equal(r.p_star_world, r0.p_star_world)
    assert r.message == r0.message


def _prism(xy: np.ndarray) -> ObjectGeometry:
    p = np.concatenate([np.c_[xy, np.zeros(len(xy))], np.c_[xy, np.full(len(xy), 0.04)]])
    return ObjectGeometry(p_world=p, base_idx=np.arange(len(xy)), base_point_world=np.zeros(3), height_m=0.04)


@pytest.mark.parametrize("xy, period", [
    (np.array([[x, y] for x in (-0.09, 0.09) for y in (-0.025, 0.025)]), 180.0),   # a long box: half the circle
    (np.array([[x, y] for x in (-0.03, 0.03) for y in (-0.03, 0.03)]), 90.0),      # a square: a quarter
    (0.04 * np.c_[np.cos(np.linspace(0, 6.28, 40)), np.sin(np.linspace(0, 6.28, 40))], 0.0),   # round: never turn
    (np.array([[0.0, 0.0], [0.15, 0.0], [0.0, 0.05]]), 360.0),                      # a wedge: the whole circle
])
def test_candidate_turns_follow_the_footprints_symmetry(xy, period):
    assert _period_deg(_hull_rel(_prism(xy)), 0.01, RefineConfig()) == period


@pytest.mark.parametrize("text, pref", [("put the ruler in the tray", None), ("lay it across the tray", "across"),
                                        ("put it down without turning", "keep"), ("don't rotate the case", "keep"),
                                        (None, None)])
def test_instruction_words_about_turning(text, pref):
    assert yaw_preference(text) == pref


def test_operator_yaw_is_taken_as_given(corridor):
    task, g, og, hm, objs = corridor
    r = refine_with_yaw(og, g.p_init_world, hm, noise_m=g.noise_m, instruction=task.instruction)
    # the operator asks for the chosen yaw turned another 180 deg: a box fits that way too
    want = r.yaw_deg + 180.0
    r2 = refine_with_yaw(og, g.p_init_world, hm, noise_m=g.noise_m, yaw_deg=want)
    assert r2.yaw_reason == "operator" and abs((r2.yaw_deg - want + 180) % 360 - 180) < 1e-6
    assert not object_collides(objs, "box", _size(task), r2.p_star_world, r2.turn_deg)
    try:   # across the corridor: not at the marker (outside the corridor, or nowhere)
        r3 = refine_with_yaw(og, g.p_init_world, hm, noise_m=g.noise_m, yaw_deg=r.yaw_deg + 90.0)
    except StageFailure:
        return
    assert r3.searched and np.hypot(*r3.offset_m[:2]) > 0.05
    assert not object_collides(objs, "box", _size(task), r3.p_star_world, r3.turn_deg)
