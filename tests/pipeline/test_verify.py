"""pipeline/verify.py: the placed object found as what rose near P* between two rendered RGB-D views
of the sample world (the bench renderer, ZED-like depth noise), and plan.py's return to the start."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from pipeline.bench.noise import StereoNoiseModel
from pipeline.bench.render import SceneRenderer, box
from pipeline.bench.sample import TABLE_Z, make_sample_task, sample_scene_parts
from pipeline.geometry import CameraIntrinsics, RGBDFrame, look_at
from pipeline.verify import find_placed

SIZE = (0.05, 0.08, 0.035)
INTR = CameraIntrinsics(fx=576.0, fy=576.0, cx=319.5, cy=239.5, width=640, height=480)
T_HOVER = look_at(eye=(0.1, 0.0, 2.3), target=(1.6, 0.0, TABLE_Z))   # ~ the demo's hover view


def shot(parts, T, seed):
    r = SceneRenderer(parts).render(INTR, T)
    depth = StereoNoiseModel().apply(r.depth_m, np.random.default_rng(seed), focal_px=INTR.fx, color=r.color)
    return RGBDFrame(r.color, depth, INTR, T)


def placed(p):
    x, y, z = p
    return box("placed", (x - SIZE[0] / 2, y - SIZE[1] / 2, z), (x + SIZE[0] / 2, y + SIZE[1] / 2, z + SIZE[2]),
               (0.95, 0.8, 0.1), role="placed")


# the far corners (2.5-2.7 m from the camera) are where the cells' centroid leaned 1-1.8 cm towards
# the camera; the points' extent keeps them within the centimetre
@pytest.mark.parametrize("p", [(1.55, 0.28, 0.762), (1.3, -0.4, TABLE_Z), (1.85, 0.4, TABLE_Z), (1.93, 0.46, TABLE_Z),
                               (1.9, -0.45, TABLE_Z), (1.6, -0.5, TABLE_Z)])
def test_the_placed_object_is_found_within_a_centimetre(p):
    parts = sample_scene_parts()
    before = shot(parts, T_HOVER, 1)
    after = shot(parts + [placed(p)], T_HOVER, 2)
    v = find_placed(before, after, np.array(p) + [0.004, -0.003, 0.0], SIZE[2])
    assert v.seen and np.linalg.norm(v.p_seen_world - p) < 0.01, v.to_json()
    assert v.message.startswith("placed object seen") and v.rise_m == pytest.approx(SIZE[2], abs=0.008)


def test_what_stood_there_before_does_not_count_and_other_views_compare_in_the_world():
    """The first object is in both views (not the change); the before-view is another camera (the
    sample task's), so only the world frame ties them."""
    parts = sample_scene_parts() + [placed((1.55, 0.28, 0.762))]
    before = shot(parts, look_at(eye=(0.75, 0.0, 1.85), target=(1.6, 0.0, TABLE_Z)), 3)
    second = (1.63, 0.28, 0.762)   # 3 cm east of the first, inside the bin (west of it hides behind the wall)
    after = shot(parts + [placed(second)], T_HOVER, 4)
    v = find_placed(before, after, np.array(second), SIZE[2])
    assert v.seen and np.linalg.norm(v.p_seen_world - second) < 0.012, v.to_json()


def test_nothing_placed_is_not_seen_and_says_why():
    parts = sample_scene_parts()
    v = find_placed(shot(parts, T_HOVER, 5), shot(parts, T_HOVER, 6), np.array([1.55, 0.28, 0.762]), SIZE[2])
    assert not v.seen and v.p_seen_world is None and "nothing rose" in v.message
    away = look_at(eye=(0.1, 0.0, 2.3), target=(-1.6, 0.0, 0.0))   # looking the other way
    v = find_placed(shot(parts, T_HOVER, 5), shot(parts, away, 6), np.array([1.55, 0.28, 0.762]), SIZE[2])
    assert not v.seen and "no depth" in v.message


def test_a_plan_can_fly_its_transit_back_after_the_climb():
    from pipeline.place import PlaceConfig, place
    from pipeline.plan import PlanConfig
    t = make_sample_task()
    start = np.array([0.0, 0.0, 2.0])
    plain = place(t.scene, t.object, pixel=[320, 240], start_p_world=start)
    back = place(t.scene, t.object, pixel=[320, 240], start_p_world=start,
                 config=PlaceConfig(plan=replace(PlanConfig(), return_to_start=True)))
    assert plain.ok and back.ok and back.plan.returns_to_start and not plain.plan.returns_to_start
    tr, tp = back.plan.trajectory, plain.plan.trajectory
    assert np.allclose(tr.p_world[-1], start) and tr.phase[-1] == "retract"
    assert np.allclose(tp.p_world[-1], plain.plan.approach_p_world)
    # the same flight up to the climb's top, then the way it came, no faster than v_return
    n = len(tp.t_s) - 1
    assert np.allclose(tr.p_world[:n], tp.p_world[:n]) and tr.t_release_s == tp.t_release_s
    extra = tr.t_s > tp.t_s[-1]
    assert np.abs(tr.v_world[extra]).max() <= PlanConfig().v_return + 1e-6   # per axis, as ruckig limits it
    assert back.to_json()["plan"]["returns_to_start"] is True


def test_at_the_far_corner_the_footprint_centre_does_not_lean_towards_the_camera():
    """2.7 m from the camera, six noise draws: the centre of the risen points' extent stays within
    8 mm of the true base point every time (the cells' centroid was 1.0-1.8 cm off towards the
    camera, its side face and the opening's uneven rim)."""
    parts, p = sample_scene_parts(), (1.93, 0.46, TABLE_Z)
    errs = []
    for seed in range(6):
        v = find_placed(shot(parts, T_HOVER, 10 + seed), shot(parts + [placed(p)], T_HOVER, 20 + seed),
                        np.array(p) + [0.004, -0.003, 0.0], SIZE[2])
        assert v.seen, v.to_json()
        errs.append(float(np.linalg.norm(v.p_seen_world - p)))
    assert max(errs) < 0.008, errs
