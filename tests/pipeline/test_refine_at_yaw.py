"""The operator's yaw (#23 override): refinement at that one yaw, the plan turning to it in the
transit, and python-fcl on the true meshes judging the turned object."""
import numpy as np
import pytest

from pipeline.bench.fcl_judge import object_collides, scene_objects
from pipeline.bench.sample import make_sample_task, sample_scene_parts
from pipeline.errors import Status
from pipeline.place import place

from .helpers import gt_pixel

SIZE = (0.05, 0.08, 0.035)   # the sample's battery: its long side along world y when held (yaw 90 deg)


@pytest.fixture(scope="module")
def task():
    return make_sample_task()


@pytest.mark.parametrize("yaw_deg", [90.0, 135.0, 180.0, -30.0])
def test_the_operators_yaw_is_the_one_placed_and_flown(task, yaw_deg):
    r = place(task.scene, task.object, pixel=gt_pixel(task), yaw_deg=yaw_deg)
    assert r.ok, r.message
    rf, held = r.refinement, 90.0
    assert rf.yaw_reason == "operator" and rf.yaw_deg == pytest.approx(yaw_deg)
    assert rf.turn_deg == pytest.approx(((yaw_deg - held + 180) % 360) - 180)
    if rf.turn_deg:
        assert "the operator's yaw" in r.message
    # the object cloud is the held one turned about its base point: its long axis follows the yaw
    p = rf.p_object_world[:, :2] - rf.p_object_world[:, :2].mean(0)
    axis = np.linalg.eigh(p.T @ p)[1][:, -1]
    assert abs(((np.degrees(np.arctan2(axis[1], axis[0])) - yaw_deg + 90) % 180) - 90) < 2.0
    # the plan turns during the transit only and releases at that yaw
    tr = r.plan.trajectory
    assert tr.release_yaw_deg == pytest.approx(yaw_deg, abs=1e-6) or abs(((tr.release_yaw_deg - yaw_deg + 180) % 360) - 180) < 1e-6
    after = tr.t_s >= r.plan.trajectory.t_s[np.argmax(np.asarray(tr.phase) == "descent")]
    assert np.ptp(tr.yaw_deg[after]) < 1e-9
    # python-fcl on the true meshes: the turned battery touches nothing where it rests
    assert not object_collides(scene_objects(sample_scene_parts()), "box", SIZE, r.p_star_world, rf.turn_deg)


@pytest.fixture(scope="module")
def slot():
    from pipeline.bench.generate import generate_task
    parts = []
    t = generate_task(107, 0, "orientation", parts_out=parts)   # a narrow slot (tests/pipeline/test_refine_yaw.py)
    return t, scene_objects(parts)


def test_in_a_slot_the_operators_yaw_is_kept_and_never_collides(slot):
    """A yaw along the slot is placed at the marker; one across it is never squeezed in: it is moved
    out to where it fits at that yaw, or refused naming the yaw - either way python-fcl on the true
    meshes finds nothing touched, and the yaw is the operator's."""
    t, objs = slot
    size = t.ground_truth["object_size_m"]
    auto = place(t.scene, t.object, pixel=gt_pixel(t), instruction=t.instruction)
    assert auto.ok and auto.refinement.turn_deg != 0.0          # the slot needs a turn
    along = auto.refinement.yaw_deg
    r = place(t.scene, t.object, pixel=gt_pixel(t), yaw_deg=along)
    assert r.ok and r.refinement.yaw_reason == "operator" and np.hypot(*r.refinement.offset_m[:2]) < 0.005
    across = along + 90.0
    r = place(t.scene, t.object, pixel=gt_pixel(t), yaw_deg=across)
    if r.ok:
        assert r.refinement.yaw_deg == pytest.approx(((across + 180) % 360) - 180)
        assert np.hypot(*r.refinement.offset_m[:2]) > 0.02      # not in the slot
        assert not object_collides(objs, t.ground_truth["object_shape"], size, r.p_star_world,
                                   r.refinement.turn_deg)
    else:
        assert r.status == Status.NO_COLLISION_FREE_POINT and f"at the yaw asked for ({((across + 180) % 360) - 180:.1f} deg world" in r.message


def test_a_yaw_that_is_not_a_number_is_refused():
    from pipeline.bench.sample import make_sample_task
    t = make_sample_task()
    with pytest.raises(ValueError, match="finite"):
        place(t.scene, t.object, pixel=gt_pixel(t), yaw_deg=float("nan"))
