"""Marker detection under the artifacts real editors produce (editor-apis.md §0, §7)."""
import cv2
import numpy as np
import pytest

from pipeline.errors import InputError, Status
from pipeline.localize.marker import detect_marker, map_to_input_grid

from ..helpers import draw_dot, gt_pixel, jpeg, map_point_forward, shift_zoom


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


def _wavy_warp(img, x0, y0, rw, rh, amp_px):
    """A smooth local displacement (an editor 're-drawing' a patch): every output pixel is an
    original pixel from a few px away, so intensities stay within the local range."""
    ry, rx = np.mgrid[0:rh, 0:rw].astype(np.float32)
    win = np.sin(np.pi * rx / rw) * np.sin(np.pi * ry / rh)
    mx = rx + x0 + amp_px * win * np.sin(2 * np.pi * ry / (rh / 2.0))
    my = ry + y0 + amp_px * win * np.cos(2 * np.pi * rx / (rw / 2.0))
    out = img.copy()
    out[y0:y0 + rh, x0:x0 + rw] = cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    return out


def _striped(scene):
    """The scene with a low-contrast striped mat (periodic texture defeats intensity tests)."""
    out = scene.copy()
    yy, xx = np.mgrid[0:160, 0:200]
    stripes = (128 + 22 * np.sin(2 * np.pi * (xx + 0.4 * yy) / 7.0)).astype(np.uint8)
    out[40:200, 60:260] = np.stack([stripes, (stripes * 0.7).astype(np.uint8), (stripes * 0.45).astype(np.uint8)], -1)
    return out


def test_local_warp_of_texture_is_scene_distorted(scene, target):
    original = _striped(scene)
    edited = _wavy_warp(draw_dot(original, *target), 60, 40, 200, 160, 7.0)
    det = detect_marker(original, edited)
    assert det.status == Status.SCENE_DISTORTED, det.message
    r = max(det.regions, key=lambda r: r["area_px"])
    assert r["kind"] == "altered" and r["moved_share"] > 0.5
    x, y, bw, bh = r["bbox"]
    assert 60 - 10 <= x and x + bw <= 260 + 10 and 40 - 10 <= y and y + bh <= 200 + 10   # located on the mat
    # the same texture, untouched, with compression and a registration shift: not a distortion
    ok = detect_marker(original, jpeg(shift_zoom(draw_dot(original, *target), 2.0, -1.5, 1.01), 80))
    assert ok.status == Status.OK, ok.message


def test_warped_green_object_is_not_taken_for_a_marker(scene, target):
    original = scene.copy()
    cv2.rectangle(original, (60, 80), (110, 180), (70, 225, 60), -1)     # a green box, away from the dot
    edited = _wavy_warp(draw_dot(original, *target), 40, 50, 140, 160, 14.0)
    det = detect_marker(original, edited)
    assert det.status == Status.SCENE_DISTORTED, det.message
    # the box's new green bulges are not dots: the one candidate is the real dot, as a suggestion
    assert len(det.blobs) == 1 and _dist(det.pixel, target) < 1.0


def test_dot_on_a_dark_green_surface_is_found(scene, target):
    """A dark green target (inside the marker's HSV box itself) still shows a neon dot drawn on it."""
    original = scene.copy()
    u, v = (int(round(x)) for x in target)
    cv2.rectangle(original, (u - 40, v - 30), (u + 40, v + 30), (35, 118, 47), -1)
    det = detect_marker(original, draw_dot(original, *target))
    assert det.status == Status.OK, det.message
    assert _dist(det.pixel, target) < 1.0


def test_close3_matches_a_whole_frame_closing():
    """The 3x3 closing computed within the mask's bounding box is the whole frame's closing."""
    from pipeline.localize.marker.masks import close3
    rng = np.random.default_rng(1)
    for _ in range(500):
        H, W = (int(v) for v in rng.integers(3, 60, 2))
        m = np.zeros((H, W), np.uint8)
        for _ in range(int(rng.integers(0, 6))):
            x, y = int(rng.integers(0, W)), int(rng.integers(0, H))
            m[y:y + int(rng.integers(1, 5)), x:x + int(rng.integers(1, 5))] = 255
        if rng.random() < 0.3:
            m[rng.random((H, W)) < 0.2] = 255
        ref = cv2.morphologyEx(m, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8)) > 0
        assert (close3(m) == ref).all()
