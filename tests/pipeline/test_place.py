import numpy as np
import pytest

from pipeline.errors import InputError, Status
from pipeline.localize.base import LocalizationResult
from pipeline.place import STAGES, place, place_task, place_with_localization

from .helpers import draw_dot, gt_pixel, jpeg


def test_marker_path_end_to_end_lands_on_the_ground_truth(sample_task):
    edited = jpeg(draw_dot(sample_task.scene.color, *gt_pixel(sample_task)), 80)
    res = place_task(sample_task, edited=edited)
    assert res.status == Status.OK, res.message
    assert np.linalg.norm(res.p_star_world - sample_task.p_gt_world) < 0.01
    assert set(STAGES) <= set(res.timings_ms) and res.timings_ms["total"] > 0
    doc = res.to_json()
    assert doc["status"] == "ok" and len(doc["trajectory"]) > 10
    assert doc["trajectory"][0]["phase"] == "transit" and doc["trajectory"][-1]["phase"] == "retract"
    assert doc["release_p_world"][2] > doc["p_star_world"][2]


def test_click_path_and_localization_result_path_agree(sample_task):
    px = gt_pixel(sample_task)
    a = place_task(sample_task, pixel=px)
    loc = LocalizationResult(pixel=px, status=Status.OK, backend="test")
    b = place_with_localization(sample_task.scene, sample_task.object, loc)
    assert a.ok and b.ok
    np.testing.assert_allclose(a.p_star_world, b.p_star_world)


def test_failed_localization_is_carried_through_with_its_stage(sample_task):
    res = place_task(sample_task, edited=sample_task.scene.color.copy())
    assert res.status == Status.NO_MARKER and res.stage == "localize"
    assert res.p_star_world is None and res.to_json()["trajectory"] == []
    loc = LocalizationResult(pixel=None, status=Status.EDITOR_BLOCKED, backend="gemini", message="IMAGE_SAFETY")
    res = place_with_localization(sample_task.scene, sample_task.object, loc)
    assert res.status == Status.EDITOR_BLOCKED and "IMAGE_SAFETY" in res.message


def test_failure_in_refinement_names_the_stage(sample_task):
    from pipeline.place import PlaceConfig
    from pipeline.refine import RefineConfig
    rim = gt_pixel(sample_task, [1.55, 0.156, 0.87])   # on the red bin's rim
    res = place_task(sample_task, pixel=rim, config=PlaceConfig(refine=RefineConfig(search_radius_m=0.01)))
    assert res.status == Status.NO_COLLISION_FREE_POINT and res.stage == "refine"
    assert res.p_init_world is not None and res.p_star_world is None
    assert "choose another point" in res.to_json()["message"]


def test_bad_pixel_is_a_typed_error(sample_task):
    with pytest.raises(InputError, match="outside the 640x480 image"):
        place_task(sample_task, pixel=(700, 10))
    with pytest.raises(InputError, match="exactly one"):
        place(sample_task.scene, sample_task.object)


def test_without_an_object_view_a_default_box_is_placed(sample_task):
    res = place(sample_task.scene, None, pixel=gt_pixel(sample_task))
    assert res.ok, res.message
    assert res.object.height_m == pytest.approx(0.05)
