"""The verdict's rule order on hand-made evidence (detection itself is tested in test_marker.py and
test_reframing.py), and the one DIS flow factory both the refinement and the local-warp test use."""
import cv2
import pytest

from pipeline.errors import Status
from pipeline.localize.marker import MarkerConfig
from pipeline.localize.marker.verdict import Evidence, verdict
from pipeline.localize.registration import RegistrationConfig, dis_flow, refinement_flow

CFG = MarkerConfig()


def _dot(u, v, area=40, score=100.0):
    return {"pixel": [u, v], "area_px": area, "score": score}


def _evidence(faint_dots=(), **kw):
    """(Evidence with kw set over an empty one, the list that records each look for faint marks)."""
    faint_calls = []

    def find_faint():
        faint_calls.append(1)
        return list(faint_dots)
    e = dict(dots=[], big_green=[], regions=[], changed_frac=0.0, margin=[], margin_wins=False, cut=False,
             framing="", find_faint=find_faint)
    e.update(kw)
    return Evidence(**e), faint_calls


def test_one_dot_is_ok_at_its_pixel():
    e, _ = _evidence(dots=[_dot(10.0, 20.0)])
    status, pixel, message, blobs = verdict(e, CFG)
    assert status == Status.OK and pixel == (10.0, 20.0) and blobs is None
    assert message == "marker at (10.0, 20.0)"


def test_out_of_view_comes_before_a_distorted_scene():
    e, _ = _evidence(dots=[_dot(10.0, 20.0)], cut=True, changed_frac=0.5)
    status, pixel, message, _ = verdict(e, CFG)
    assert status == Status.MARKER_OUT_OF_VIEW and pixel is None and "cut off" in message


def test_a_distorted_scene_comes_before_ambiguity_and_keeps_the_best_dot_as_suggestion():
    e, _ = _evidence(dots=[_dot(10.0, 20.0), _dot(50.0, 60.0)], changed_frac=CFG.distorted_frac * 2)
    status, pixel, _, _ = verdict(e, CFG)
    assert status == Status.SCENE_DISTORTED and pixel == (10.0, 20.0)


def test_a_dominant_new_object_is_hallucinated_scattered_novelty_is_distortion():
    regions = [{"area_px": 900, "kind": "new_object"}, {"area_px": 100, "kind": "altered"}]
    assert verdict(_evidence(dots=[_dot(1.0, 2.0)], regions=regions)[0], CFG)[0] == Status.OBJECT_HALLUCINATED
    regions = [{"area_px": 100, "kind": "new_object"}, {"area_px": 900, "kind": "altered"}]
    assert verdict(_evidence(dots=[_dot(1.0, 2.0)], regions=regions)[0], CFG)[0] == Status.SCENE_DISTORTED


@pytest.mark.parametrize("second_score, expected", [(50.0, Status.AMBIGUOUS_MARKER), (5.0, Status.OK)])
def test_a_second_dot_is_ambiguous_only_when_comparable(second_score, expected):
    e, _ = _evidence(dots=[_dot(1.0, 2.0), _dot(30.0, 40.0, score=second_score)])
    assert verdict(e, CFG)[0] == expected


def test_faint_marks_are_looked_for_only_without_a_clear_dot():
    e, calls = _evidence(dots=[_dot(1.0, 2.0)], faint_dots=[_dot(5.0, 6.0)])
    verdict(e, CFG)
    assert calls == []
    e, calls = _evidence(faint_dots=[_dot(5.0, 6.0, area=50)])
    status, pixel, _, blobs = verdict(e, CFG)
    assert status == Status.FAINT_MARKER and pixel == (5.0, 6.0) and calls == [1]
    assert blobs == [{"pixel": [5.0, 6.0], "area_px": 50, "score": 100.0}]


def test_nothing_is_no_marker():
    status, pixel, _, blobs = verdict(_evidence()[0], CFG)
    assert status == Status.NO_MARKER and pixel is None and blobs is None


def test_dis_flow_keeps_the_presets_settings_unless_told():
    fast = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_FAST)
    d = dis_flow(cv2.DISOPTICAL_FLOW_PRESET_FAST)
    assert (d.getFinestScale(), d.getPatchSize(), d.getVariationalRefinementIterations()) == (
        fast.getFinestScale(), fast.getPatchSize(), fast.getVariationalRefinementIterations())
    r = refinement_flow(RegistrationConfig())
    assert r.getFinestScale() == 1 and r.getVariationalRefinementIterations() == 0
    assert r.getPatchSize() == fast.getPatchSize()
