"""Edits that come back re-framed (cropped to a square, padded, 3:2, zoomed, rotated), each with
JPEG or WebP and a global colour shift: the dot is found where it was drawn, the refusals still
hold, and a dot where the edit shows no input is `marker_out_of_view`."""
from dataclasses import replace

import cv2
import numpy as np
import pytest

from pipeline.bench.editsim import REFRAMINGS, reframe
from pipeline.bench.sample import make_sample_task
from pipeline.errors import Status
from pipeline.localize.marker import MarkerConfig, detect_marker
from pipeline.task import read_color

from ..helpers import draw_dot, gt_pixel
from .test_marker import _striped, _wavy_warp

CODECS = ("jpeg", "webp")


def _colour_shift(img):
    x = (img.astype(np.float32) / 255.0) ** 1.08 * 255.0 * np.array([1.06, 0.95, 1.04]) + np.array([6.0, -4.0, 8.0])
    return np.clip(x, 0, 255).astype(np.uint8)


def _codec(img, codec):
    ext, flag, q = (".jpg", cv2.IMWRITE_JPEG_QUALITY, 78) if codec == "jpeg" else (".webp", cv2.IMWRITE_WEBP_QUALITY, 72)
    ok, buf = cv2.imencode(ext, cv2.cvtColor(img, cv2.COLOR_RGB2BGR), [flag, q])
    return cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def edit_like_a_provider(img, kind, codec, keep, seed=0):
    """What a provider sends back: colour-shifted, re-framed, compressed."""
    out, info = reframe(_colour_shift(img), kind, np.random.default_rng(seed), keep)
    return _codec(out, codec), info


@pytest.fixture(scope="module")
def scenes(sample_task):
    big = make_sample_task(1280, 720)
    return {"640x480": (sample_task.scene.color, gt_pixel(sample_task)),
            "1280x720": (big.scene.color, gt_pixel(big))}


def _dist(a, b):
    return float(np.hypot(a[0] - b[0], a[1] - b[1]))


@pytest.mark.parametrize("size", ["640x480", "1280x720"])
@pytest.mark.parametrize("codec", CODECS)
@pytest.mark.parametrize("kind", REFRAMINGS)
def test_reframed_edit_finds_the_dot_on_the_input_grid(scenes, size, codec, kind):
    img, target = scenes[size]
    r = max(6, img.shape[1] // 100)
    edited, info = edit_like_a_provider(draw_dot(img, *target, r=r), kind, codec, [target])
    if kind in ("crop_square", "pad_square"):
        assert edited.shape[:2] == (1024, 1024)
    det = detect_marker(img, edited)
    assert det.status == Status.OK, det.message
    assert _dist(det.pixel, target) < 2.0 * img.shape[1] / 640
    s = det.summary()
    assert s["registration_kind"] and np.isfinite(s["registration_residual"]) and s["registration_residual"] < 0.1
    # the framings the per-axis resize cannot explain go through the keypoint registration
    if kind in ("crop_square", "pad_square", "reframe_3_2"):
        assert s["registration_kind"].startswith("orb"), s["registration"]
    if kind in ("crop_square", "reframe_3_2") and size == "1280x720":
        assert s["coverage"] < 0.9      # part of the input is not in the edit, and that is no change


NEGATIVES = ("no_dot", "two_dots", "hallucinated", "local_warp")


@pytest.mark.parametrize("kind", REFRAMINGS)
@pytest.mark.parametrize("negative", NEGATIVES)
def test_refusals_still_hold_after_registration(sample_task, kind, negative):
    scene = sample_task.scene.color
    target = gt_pixel(sample_task)
    original = scene
    keep = [target]
    if negative == "no_dot":
        edit, expected = scene.copy(), Status.NO_MARKER
    elif negative == "two_dots":
        edit, expected = draw_dot(draw_dot(scene, *target), 380, 330), Status.AMBIGUOUS_MARKER
        keep.append((380, 330))
    elif negative == "hallucinated":
        edit = draw_dot(scene, *target)
        cv2.rectangle(edit, (250, 280), (320, 360), (230, 60, 200), -1)     # a new magenta box
        expected = Status.OBJECT_HALLUCINATED
        keep += [(250, 280), (320, 360)]
    else:
        original = _striped(scene)
        edit, expected = _wavy_warp(draw_dot(original, *target), 60, 40, 200, 160, 7.0), Status.SCENE_DISTORTED
        keep += [(110, 90), (210, 150)]
    edited, _ = edit_like_a_provider(edit, kind, "jpeg", keep)
    det = detect_marker(original, edited)
    assert det.status == expected, f"{det.status}: {det.message} ({det.summary()['registration']})"
    assert det.message


def test_dot_drawn_in_the_padding_is_marker_out_of_view(scenes):
    img, target = scenes["1280x720"]
    edited, info = edit_like_a_provider(img, "pad_square", "webp", [target])   # no dot on the scene...
    bar = float(np.array(info["M"])[1, 2])
    edited = draw_dot(edited, 512, bar / 2, r=6)                                 # ...but one in the top bar
    det = detect_marker(img, edited)
    assert det.status == Status.MARKER_OUT_OF_VIEW, det.message
    assert det.pixel is None
    assert "cropped or padded" in det.message and "click" in det.message
    assert det.margin_blobs and det.margin_blobs[0]["pixel"][1] < 0      # above the input's top edge
    assert str(det.status) == "marker_out_of_view"


def test_dot_cut_by_the_crop_edge_is_marker_out_of_view(scenes):
    img, _ = scenes["1280x720"]
    h, w = img.shape[:2]
    x0 = (w - h) // 2
    # the model's square crop cuts its own dot in half at the crop's left edge
    dotted = draw_dot(img, x0 + 1, h / 2, r=10)
    M = np.array([[1024 / h, 0, -x0 * 1024 / h], [0, 1024 / h, 0]])
    edited = cv2.warpAffine(dotted, M, (1024, 1024), flags=cv2.INTER_AREA)
    det = detect_marker(img, edited)
    assert det.status == Status.MARKER_OUT_OF_VIEW, det.message


def _green_mug(img):
    """img with a bright green mug (dark-green seams on it), like the benchmark scenes' green objects."""
    out = img.copy()
    cx, cy = 420, 520
    cv2.circle(out, (cx, cy), 40, (83, 225, 47), -1)
    for dx in (-20, -6, 8, 22):
        out[cy - 30:cy + 30, cx + dx:cx + dx + 2] = (44, 121, 25)
    return out, (cx, cy)


def _zoomed_like_a_provider(img, keep):
    """An 8 % zoom with a brightening colour shift and JPEG 75 (what made the speck below)."""
    x = (img.astype(np.float32) / 255.0) ** 0.865 * 255.0 * np.array([0.985, 1.026, 1.046]) + np.array([8.6, 7.7, 7.9])
    out, _ = reframe(np.clip(x, 0, 255).astype(np.uint8), "zoom_in", np.random.default_rng(1), keep)
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(out, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 75])
    return cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def test_resampled_green_object_is_no_marker_but_a_dot_beside_it_is():
    # A zoom blends a green object's rim with the colour-shifted background: a few pixels come out
    # greener than the original *at* those pixels (the marker test without its neighbourhood check
    # took a 9-px speck there for the marker: ok, 47 cm off on benchmark task 047) - but no pixel is
    # greener than the original's greenest within 1 px, which a drawn dot always is. (A dot drawn on
    # the mug itself is not found under this colour shift either way: G saturates on both.)
    img, (cx, cy) = _green_mug(make_sample_task(1280, 720).scene.color)
    edited = _zoomed_like_a_provider(img, [(cx, cy)])
    old = detect_marker(img, edited, replace(MarkerConfig(), min_green_gain_local=None))
    assert old.status == Status.OK and old.blobs[0]["area_px"] < 20      # the speck the check is for
    det = detect_marker(img, edited)
    assert det.status == Status.NO_MARKER, det.message
    # dots beside the mug, one touching its rim, are still found where they were drawn
    for target in ((cx + 50.0, cy + 5.0), (cx + 80.0, cy + 30.0), (cx - 30.0, cy - 45.0)):
        det = detect_marker(img, _zoomed_like_a_provider(draw_dot(img, *target, r=12), [(cx, cy), target]))
        assert det.status == Status.OK, det.message
        assert _dist(det.pixel, target) < 2.0


def _real(rgbd_real, folder, name):
    return read_color(rgbd_real / folder / "color" / name, "color")


@pytest.mark.parametrize("codec", CODECS)
@pytest.mark.parametrize("kind", REFRAMINGS)
@pytest.mark.parametrize("frame", [("ycb-video-posecnn", "000003-color.png", (400, 300)),
                                   ("tum-fr2-desk-slambook", "1.png", (330, 400))])
def test_reframed_edits_of_real_frames(rgbd_real, frame, kind, codec):
    folder, name, target = frame
    img = _real(rgbd_real, folder, name)
    edited, _ = edit_like_a_provider(draw_dot(img, *target, r=7), kind, codec, [target])
    det = detect_marker(img, edited)
    assert det.status == Status.OK, f"{det.message} {det.summary()['registration']}"
    assert _dist(det.pixel, target) < 2.0
    none = detect_marker(img, edit_like_a_provider(img, kind, codec, [target])[0])
    # never a placement; on these real frames a colour shift + codec leaves a faint green-ward speck
    # that the faint test reports for confirmation (it does without any re-framing too)
    assert none.status in (Status.NO_MARKER, Status.FAINT_MARKER), none.message


def _same_detection(a, b):
    sa, sb = a.summary(), b.summary()
    sa["registration"].pop("ms"), sb["registration"].pop("ms")
    assert sa == sb
    for m in ("marker_mask", "change_mask", "covered_mask", "registered"):
        x, y = getattr(a, m), getattr(b, m)
        assert (x is None and y is None) or np.array_equal(x, y), m


@pytest.mark.parametrize("negative", [None, "local_warp"])
@pytest.mark.parametrize("kind", ("clean",) + REFRAMINGS)
def test_a_prepared_input_gives_the_same_detection(scenes, kind, negative):
    """What the backends make of the input while the model call is in flight (prepare_input) is what
    detection would make of it: the same status, pixel, warp, masks, also after it was pickled into a
    worker process (which leaves the quick-to-make copies behind and makes them again)."""
    import pickle

    from pipeline.localize.marker import PreparedInput, prepare_input
    img, target = scenes["1280x720"]
    original = img if negative is None else _striped(img)
    edit = draw_dot(original, *target, r=12)
    if negative:
        edit = _wavy_warp(edit, 120, 80, 400, 320, 14.0)
    edited = cv2.resize(edit, (1376, 768)) if kind == "clean" else edit_like_a_provider(edit, kind, "jpeg", [target])[0]
    cold = detect_marker(original, edited)
    assert cold.status == (Status.OK if negative is None else Status.SCENE_DISTORTED), cold.message
    prep = prepare_input(original)
    # it did the input's work: keypoints, corners, gradients, the change tests' copies
    assert {k[0] for k in prep.grey.memo} >= {"keypoints", "corners", "gradmag"}
    assert {k[0] for k in prep._memo} >= {"rgb_small", "range3", "blur1", "textured"}
    sent = pickle.loads(pickle.dumps(prep))
    assert isinstance(sent, PreparedInput) and "range3" not in {k[0] for k in sent._memo}
    everything = (prep.rgb, prep.grey.full, prep.grey._at, prep.grey.memo, prep._memo)
    assert len(pickle.dumps(prep)) < 0.6 * len(pickle.dumps(everything))
    for p in (prep, sent):
        _same_detection(cold, detect_marker(p, edited))


def test_a_prepared_input_serves_another_configuration(scenes):
    """Prepared with the default settings, detected with others (SIFT keypoints, no flow test): what
    the preparation made is keyed by its settings, so the rest is made on demand, as without it."""
    from pipeline.localize.marker import prepare_input
    from pipeline.localize.registration import RegistrationConfig
    img, target = scenes["1280x720"]
    edited, _ = edit_like_a_provider(draw_dot(img, *target, r=12), "pad_square", "jpeg", [target])
    cfg = MarkerConfig(registration=RegistrationConfig(features="sift"), structure_check=False)
    cold = detect_marker(img, edited, cfg)
    assert cold.status == Status.OK and cold.registration.kind.startswith("sift"), cold.summary()["registration"]
    _same_detection(cold, detect_marker(prepare_input(img), edited, cfg))


@pytest.mark.parametrize("kind", ("pad_square", "zoom_in"))
def test_the_early_local_warp_flow_gives_the_same_detection(scenes, kind):
    """The local-warp test's flow started beside the marker masks (on another thread) decides as the
    flow made in turn does: a local warp under a re-framing is still refused, a clean one still ok."""
    img, target = scenes["1280x720"]
    striped = _striped(img)
    for original, edit, expected in ((img, draw_dot(img, *target, r=12), Status.OK),
                                     (striped, _wavy_warp(draw_dot(striped, *target, r=12), 120, 80, 400, 320, 14.0),
                                      Status.SCENE_DISTORTED)):
        edited, _ = edit_like_a_provider(edit, kind, "jpeg", [target])
        early = detect_marker(original, edited)
        assert early.status == expected, early.message
        assert "flow_wait" in early.timings_ms          # the flow was started early, on the other thread
        in_turn = detect_marker(original, edited, MarkerConfig(early_flow=False))
        assert "flow_wait" not in in_turn.timings_ms
        _same_detection(early, in_turn)


def _detect_in_child(img, edited, q):
    q.put(str(detect_marker(img, edited).status))


def test_detection_in_a_forked_child_does_not_wait_on_the_parents_flow_thread(scenes):
    """The early flow's thread is per process: a child forked after the parent used it (a fork-based
    multiprocessing pool) gets its own instead of queueing work for a thread that does not exist there."""
    import multiprocessing as mp
    img, target = scenes["1280x720"]
    edited, _ = edit_like_a_provider(draw_dot(img, *target, r=12), "pad_square", "jpeg", [target])
    assert detect_marker(img, edited).status == Status.OK       # the parent's flow thread now exists
    ctx = mp.get_context("fork")
    q = ctx.Queue()
    child = ctx.Process(target=_detect_in_child, args=(img, edited, q))
    child.start()
    child.join(60)
    alive = child.is_alive()
    if alive:
        child.kill()
    assert not alive and child.exitcode == 0
    assert q.get(timeout=5) == "ok"
