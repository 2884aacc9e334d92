"""Collision-aware refinement, checked against python-fcl on the scene's true meshes."""
import fcl
import numpy as np
import pytest

from pipeline.bench.sample import sample_scene_parts
from pipeline.errors import Status, StageFailure
from pipeline.ground import ground_pixel
from pipeline.objects import object_geometry
from pipeline.refine import RefineConfig, refine
from pipeline.scene_model import build_scene_model

from .helpers import fcl_objects, gt_pixel

BATTERY = (0.05, 0.08, 0.035)
BIN = dict(x0=1.40, x1=1.70, y0=0.15, y1=0.41, wall=0.012, floor=0.762, rim=0.87)


@pytest.fixture(scope="module")
def setup(sample_task):
    return object_geometry(sample_task.object), build_scene_model(sample_task.scene)


@pytest.fixture(scope="module")
def scene_fcl():
    return fcl_objects(sample_scene_parts())


def _battery_box(p_star, shrink=0.002):
    sx, sy, sz = (s - 2 * shrink for s in BATTERY)
    c = np.array(p_star, float) + [0, 0, BATTERY[2] / 2 + shrink]
    return fcl.CollisionObject(fcl.Box(sx, sy, sz), fcl.Transform(c))


def _collides(scene_fcl, p_star):
    box = _battery_box(p_star)
    return any(fcl.collide(box, o, fcl.CollisionRequest(), fcl.CollisionResult()) for o in scene_fcl)


def _gap_below(scene_fcl, p_star):
    """Distance from the object's bottom to the scene (contact -> ~0)."""
    box = _battery_box(p_star, shrink=0.0)
    return min(fcl.distance(box, o, fcl.DistanceRequest(), fcl.DistanceResult()) for o in scene_fcl)


def _p_init(sample_task, p_world):
    return ground_pixel(sample_task.scene, gt_pixel(sample_task, p_world)).p_init_world


def test_marker_inside_the_bin_stays_there_resting_on_its_floor(sample_task, setup, scene_fcl):
    og, hm = setup
    p_init = _p_init(sample_task, [1.55, 0.28, BIN["floor"]])
    r = refine(og, p_init, hm)
    assert not r.searched
    assert np.hypot(*(r.p_star_world[:2] - p_init[:2])) < 0.005
    assert r.p_star_world[2] == pytest.approx(BIN["floor"], abs=0.005)
    assert not _collides(scene_fcl, r.p_star_world)
    assert _gap_below(scene_fcl, r.p_star_world) < 0.006


@pytest.mark.parametrize("rim_xy", [(1.55, BIN["y0"] + 0.006), (BIN["x1"] - 0.006, 0.28), (BIN["x0"] + 0.009, 0.30)])
def test_marker_on_the_bins_rim_is_moved_off_the_rim_to_a_resting_spot(sample_task, setup, scene_fcl, rim_xy):
    og, hm = setup
    p_init = _p_init(sample_task, [*rim_xy, BIN["rim"]])
    assert p_init[2] == pytest.approx(BIN["rim"], abs=0.01)   # the marker really is on the rim
    r = refine(og, p_init, hm)
    assert r.searched, "an object balanced on a 12 mm rim is not a placement"
    assert r.p_star_world[2] < BIN["rim"] - 0.05               # inside the bin or beside it, not on top
    assert np.hypot(*r.offset_m[:2]) <= 0.07                   # and near the marker
    assert not _collides(scene_fcl, r.p_star_world)
    assert _gap_below(scene_fcl, r.p_star_world) < 0.006


def test_marker_on_the_rims_inner_edge_goes_into_the_bin(sample_task, setup, scene_fcl):
    og, hm = setup
    p_init = _p_init(sample_task, [BIN["x1"] - 0.006, 0.28, BIN["rim"]])
    r = refine(og, p_init, hm)
    assert BIN["x0"] + BIN["wall"] < r.p_star_world[0] < BIN["x1"] - BIN["wall"]
    assert r.p_star_world[2] == pytest.approx(BIN["floor"], abs=0.006)


def test_lateral_collision_is_resolved_to_the_nearest_free_point(sample_task, setup, scene_fcl):
    og, hm = setup
    # on the table, 2 cm from the bin's outer wall: the 8 cm-long battery would overlap the wall
    p_init = _p_init(sample_task, [1.55, BIN["y0"] - 0.02, 0.75])
    from pipeline.refine import Refinement  # noqa: F401
    assert _collides(scene_fcl, p_init)
    r = refine(og, p_init, hm)
    assert r.searched
    assert not _collides(scene_fcl, r.p_star_world)
    assert r.p_star_world[2] == pytest.approx(0.75, abs=0.005)
    moved = np.hypot(*r.offset_m[:2])
    # the nearest free spot is ~2 cm + margin away along -y; nothing much farther
    assert 0.015 <= moved <= 0.045
    assert r.offset_m[1] < 0


def test_no_free_point_within_the_bound_is_reported(sample_task, setup):
    og, hm = setup
    p_init = _p_init(sample_task, [1.55, BIN["y0"] + 0.006, BIN["rim"]])
    with pytest.raises(StageFailure) as e:
        refine(og, p_init, hm, RefineConfig(search_radius_m=0.02))
    assert e.value.status == Status.NO_COLLISION_FREE_POINT
    assert "2 cm" in e.value.message


def test_marker_on_a_vertical_face_with_nothing_below_is_off_surface(setup):
    og, hm = setup
    with pytest.raises(StageFailure) as e:
        refine(og, np.array([1.05, 0.0, 0.6]), hm)   # in the air beside the table's edge
    assert e.value.status == Status.OFF_SURFACE


def test_point_outside_the_mapped_scene_is_off_surface(setup):
    og, hm = setup
    with pytest.raises(StageFailure) as e:
        refine(og, np.array([30.0, 0.0, 0.7]), hm)
    assert e.value.status == Status.OFF_SURFACE


def test_depth_noise_far_from_the_camera_does_not_push_a_good_point_sideways(sample_task):
    """Stereo noise (sigma ~8 mm) biases the max-height map upwards; tolerances follow the noise
    measured on the marker's surface, so a correct point stays put."""
    from pipeline.geometry import RGBDFrame
    from pipeline.place import place
    scene = sample_task.scene
    rng = np.random.default_rng(3)
    noisy = scene.depth_m + rng.normal(0, 0.008, scene.depth_m.shape).astype(np.float32) * (scene.depth_m > 0)
    frame = RGBDFrame(scene.color, noisy, scene.intrinsics, scene.T_world_cam)
    target = [1.55, -0.05, 0.75]                       # open table between bin and tray
    g = ground_pixel(frame, gt_pixel(sample_task, target))
    assert 0.003 < g.noise_m < 0.012                   # the grounding stage measures the noise
    res = place(frame, sample_task.object, pixel=gt_pixel(sample_task, target))
    assert res.ok, res.message
    assert not res.refinement.searched
    assert np.linalg.norm(res.p_star_world - target) < 0.01
    # control: with fixed tolerances the same point is pushed sideways by the noise alone
    from pipeline.place import PlaceConfig
    fixed = place(frame, sample_task.object, pixel=gt_pixel(sample_task, target),
                  config=PlaceConfig(refine=RefineConfig(noise_sigmas=0.0)))
    assert not fixed.ok or fixed.refinement.searched


def test_a_far_shelf_top_under_correlated_stereo_noise_is_not_rested_inside_the_board():
    """Generated task 24 (stereo, the parcel on a shelf top 2.5 m out): every reading under the marker
    shares one correlated disparity error, so their median lies 4 mm below the true top and the object
    rested there is in the board (python-fcl on the true meshes). The rest lifts by the sensor's common
    share of the measured scatter; clean depth keeps the median depth."""
    from dataclasses import replace

    from pipeline.bench.fcl_judge import object_collides, scene_objects
    from pipeline.bench.generate import generate_task
    from pipeline.place import config_for_task, place_task
    parts: list = []
    task = generate_task(24, 0, "direct_surface", parts_out=parts)
    objs, gt = scene_objects(parts), task.ground_truth
    res = place_task(task, pixel=tuple(gt["pixel"]))
    assert res.ok and not res.refinement.searched, res.message
    hm, sigma = res.scene_model, res.grounding.noise_m
    cap = hm.sensor.sigma_m(hm.camera_depth_m(res.p_init_world))
    lift = res.p_star_world[2] - res.p_init_world[2]
    assert lift == pytest.approx(hm.sensor.common_frac * min(sigma, cap), abs=1e-6) and lift > 0.001
    assert not object_collides(objs, gt["object_shape"], gt["object_size_m"], res.p_star_world)
    # control: resting at the marker's median depth, the same pose is in the board
    base = config_for_task(task)
    flat = place_task(task, pixel=tuple(gt["pixel"]), config=replace(base, refine=replace(base.refine, rest_lift_sigmas=0.0)))
    assert flat.p_star_world[2] == pytest.approx(flat.p_init_world[2])
    assert object_collides(objs, gt["object_shape"], gt["object_size_m"], flat.p_star_world)


def test_on_clean_depth_the_object_rests_at_the_markers_depth(sample_task):
    target = [1.55, -0.05, 0.75]                       # open table between bin and tray
    from pipeline.place import place
    res = place(sample_task.scene, sample_task.object, pixel=gt_pixel(sample_task, target))
    assert res.ok and not res.refinement.searched, res.message
    assert abs(res.p_star_world[2] - res.p_init_world[2]) < 0.0005
