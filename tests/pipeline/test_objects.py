import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.objects import footprint_centroid, object_geometry
from pipeline.task import ObjectObservation


def test_base_point_is_the_footprint_centre_at_the_low_end(sample_task):
    og = object_geometry(sample_task.object)
    # the battery sits centred at (-1.5, 0) on a 0.30 m pedestal, 0.05 x 0.08 x 0.035 m
    assert np.hypot(*(og.base_point_world[:2] - [-1.5, 0.0])) < 0.006
    assert og.base_point_world[2] == pytest.approx(0.30, abs=0.008)
    assert og.height_m == pytest.approx(0.035, abs=0.008)
    base = og.p_base_world
    assert len(base) > 0 and np.all(base[:, 2] <= og.base_point_world[2] + 0.0081)


def test_alignment_translation_puts_the_base_on_p_init(sample_task):
    og = object_geometry(sample_task.object)
    p_init = np.array([1.55, 0.28, 0.762])
    t = og.translation_to(p_init)
    np.testing.assert_allclose(og.base_point_world + t, p_init)


def test_outliers_below_and_around_the_object_are_removed(sample_task):
    obs = sample_task.object
    depth = obs.frame.depth_m.copy()
    ys, xs = np.nonzero(obs.mask)
    depth[ys[::97], xs[::97]] += 0.4   # flying pixels 40 cm behind the object
    from pipeline.geometry import RGBDFrame
    noisy = ObjectObservation(RGBDFrame(obs.frame.color, depth, obs.frame.intrinsics, obs.frame.T_world_cam), obs.mask)
    og = object_geometry(noisy)
    assert og.base_point_world[2] == pytest.approx(0.30, abs=0.01)


def test_empty_mask_is_a_typed_error(sample_task):
    with pytest.raises(InputError, match="object.mask: is empty"):
        ObjectObservation(sample_task.object.frame, np.zeros_like(sample_task.object.mask))


def test_footprint_centroid_of_a_square():
    g = np.stack(np.meshgrid(np.linspace(0, 1, 5), np.linspace(0, 2, 9)), -1).reshape(-1, 2)
    g = np.vstack([g, [[0, 0]] * 30])   # many duplicate points at one corner do not pull it
    np.testing.assert_allclose(footprint_centroid(g), [0.5, 1.0], atol=1e-9)
