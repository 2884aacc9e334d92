"""Marker detection under the artifacts real editors produce (editor-apis.md §0, §7)."""
import cv2
import numpy as np
import pytest

from pipeline.errors import InputError, Status
from pipeline.localize.marker import detect_marker, map_to_input_grid

from .helpers import draw_dot, gt_pixel, jpeg, map_point_forward, shift_zoom


@pytest.fixture(scope="module")
def scene(sample_task):
    return sample_task.scene.color


@pytest.fixture(scope="module")
def target(sample_task):
    return gt_pixel(sample_task)


def _dist(a, b):
    return float(np.hypot(a[0] - b[0], a[1] - b[1]))


def test_clean_dot_is_found_at_its_centre(scene, target):
    det = detect_marker(scene, draw_dot(scene, *target))
    assert det.status == Status.OK, det.message
    assert _dist(det.pixel, target) < 1.0


@pytest.mark.parametrize("size", [(1184, 864), (1200, 896), (1024, 1024), (1376, 768), (320, 240)])
def test_resized_and_reframed_outputs_map_back_to_the_input_grid(scene, target, size):
    h, w = scene.shape[:2]
    edited = cv2.resize(draw_dot(scene, *target, r=7), size, interpolation=cv2.INTER_LINEAR)
    det = detect_marker(scene, edited)
    assert det.status == Status.OK, det.message
    assert _dist(det.pixel, target) < 2.0
    assert map_to_input_grid(edited, w, h).shape == scene.shape


def test_jpeg_compressed_edit(scene, target):
    det = detect_marker(scene, jpeg(draw_dot(scene, *target), quality=60))
    assert det.status == Status.OK, det.message
    assert _dist(det.pixel, target) < 1.5


def test_few_pixel_shift_and_zoom_is_registered_away(scene, target):
    h, w = scene.shape[:2]
    edited = shift_zoom(draw_dot(scene, *target), dx=8, dy=-6, zoom=1.03)
    moved = map_point_forward(*target, 8, -6, 1.03, w, h)
    assert _dist(moved, target) > 5  # without registration the dot would be read 5+ px off
    det = detect_marker(scene, edited)
    assert det.status == Status.OK, det.message
    assert _dist(det.pixel, target) < 1.5


def test_global_lighting_change_is_not_a_scene_change(scene, target):
    edited = np.clip(draw_dot(scene, *target).astype(np.float32) * [1.12, 1.05, 0.92] + 12, 0, 255).astype(np.uint8)
    det = detect_marker(scene, edited)
    assert det.status == Status.OK, det.message
    assert _dist(det.pixel, target) < 1.0


def test_green_object_already_in_the_scene_is_not_the_marker(scene, target):
    original = scene.copy()
    cv2.rectangle(original, (420, 300), (470, 340), (40, 210, 50), -1)   # a green box on the table
    cv2.circle(original, (120, 420), 14, (57, 255, 20), -1)              # even a neon-green sticker
    det = detect_marker(original, draw_dot(original, *target))
    assert det.status == Status.OK, det.message
    assert _dist(det.pixel, target) < 1.0
    none = detect_marker(original, original.copy())
    assert none.status == Status.NO_MARKER


def test_two_dots_are_ambiguous_not_a_silent_pick(scene, target):
    det = detect_marker(scene, draw_dot(draw_dot(scene, *target), 450, 320))
    assert det.status == Status.AMBIGUOUS_MARKER
    assert det.pixel is None
    assert len(det.blobs) == 2
    assert "click" in det.message


def test_no_dot(scene):
    det = detect_marker(scene, jpeg(scene, 85))
    assert det.status == Status.NO_MARKER
    assert det.pixel is None


def test_faint_dot_is_reported_with_its_position(scene, target):
    dot = draw_dot(scene, *target)
    faint = (0.7 * scene + 0.3 * dot).astype(np.uint8)  # the model drew a barely-there dot
    det = detect_marker(scene, faint)
    assert det.status == Status.FAINT_MARKER
    assert _dist(det.pixel, target) < 1.5


def test_hallucinated_object_is_flagged(scene, target):
    edited = draw_dot(scene, *target)
    cv2.rectangle(edited, (400, 280), (470, 360), (230, 60, 200), -1)    # a new magenta box
    det = detect_marker(scene, edited)
    assert det.status == Status.OBJECT_HALLUCINATED
    assert det.regions and det.regions[0]["kind"] == "new_object"


def test_distorted_scene_is_flagged(scene, target):
    edited = draw_dot(scene, *target)
    h, w = edited.shape[:2]
    # re-render a large part of the scene differently (the edit "redrew" the table)
    edited[h // 2:, :] = cv2.GaussianBlur(np.roll(edited[h // 2:, :], 25, axis=1), (15, 15), 0)
    det = detect_marker(scene, edited)
    assert det.status == Status.SCENE_DISTORTED
    assert det.changed_frac > 0.02 or any(r["kind"] == "altered" for r in det.regions)


def test_bad_images_raise_typed_errors(scene):
    with pytest.raises(InputError, match="edited image"):
        detect_marker(scene, np.zeros((8, 8, 3), np.uint8))
    with pytest.raises(InputError, match="uint8"):
        detect_marker(scene, scene.astype(np.float32))
