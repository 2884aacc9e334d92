import json
import shutil

import cv2
import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.task import load_task, save_task


@pytest.fixture()
def task_dir(tmp_path, sample_task):
    return save_task(sample_task, tmp_path / "t")


def _edit(task_dir, fn):
    p = task_dir / "task.json"
    doc = json.loads(p.read_text())
    fn(doc)
    p.write_text(json.dumps(doc))


def test_save_load_round_trip(task_dir, sample_task):
    t = load_task(task_dir)
    assert t.instruction == sample_task.instruction
    np.testing.assert_allclose(t.scene.depth_m, sample_task.scene.depth_m, atol=1e-3)
    np.testing.assert_array_equal(t.scene.color, sample_task.scene.color)
    np.testing.assert_allclose(t.scene.T_world_cam, sample_task.scene.T_world_cam)
    np.testing.assert_array_equal(t.object.mask, sample_task.object.mask)
    np.testing.assert_allclose(t.p_gt_world, sample_task.p_gt_world)
    assert t.ground_truth["region"]["type"] == "box_xy"   # extra keys are kept


@pytest.mark.parametrize("mutate, field, text", [
    (lambda d: d.pop("instruction"), "instruction", "non-empty"),
    (lambda d: d["scene"].pop("depth_scale"), "scene.depth_scale", "missing"),
    (lambda d: d["scene"].__setitem__("depth_scale", -1), "scene.depth_scale", "positive"),
    (lambda d: d["scene"]["intrinsics"].pop("fx"), "scene.intrinsics", "missing fx"),
    (lambda d: d["scene"]["intrinsics"].__setitem__("width", 320), "scene.intrinsics", "are for 320x480"),
    (lambda d: d["scene"].__setitem__("T_world_cam", [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]),
     "scene.T_world_cam", "orthonormal"),
    (lambda d: d["object"].__setitem__("mask", "nope.png"), "object.mask", "file not found"),
    (lambda d: d["ground_truth"].__setitem__("p_world", [1, 2]), "ground_truth.p_world", "[x, y, z]"),
])
def test_bad_task_json_names_the_field(task_dir, mutate, field, text):
    _edit(task_dir, mutate)
    with pytest.raises(InputError) as e:
        load_task(task_dir)
    assert e.value.field == field, str(e.value)
    assert text in str(e.value)


def test_mismatched_color_and_depth_sizes(task_dir):
    d = cv2.imread(str(task_dir / "scene_depth.png"), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(task_dir / "scene_depth.png"), cv2.resize(d, (320, 240), interpolation=cv2.INTER_NEAREST))
    with pytest.raises(InputError, match="scene.depth: size 320x240 does not match color 640x480"):
        load_task(task_dir)


def test_all_zero_depth_and_empty_mask(task_dir, tmp_path):
    other = tmp_path / "copy"
    shutil.copytree(task_dir, other)
    cv2.imwrite(str(task_dir / "scene_depth.png"), np.zeros((480, 640), np.uint16))
    with pytest.raises(InputError, match="scene.depth: has no valid reading"):
        load_task(task_dir)
    cv2.imwrite(str(other / "object_mask.png"), np.zeros((480, 640), np.uint8))
    with pytest.raises(InputError, match="object.mask: is empty"):
        load_task(other)


def test_8bit_depth_png_is_refused(task_dir):
    cv2.imwrite(str(task_dir / "scene_depth.png"), np.ones((480, 640), np.uint8))
    with pytest.raises(InputError, match="16-bit"):
        load_task(task_dir)


def test_not_a_task_dir(tmp_path):
    with pytest.raises(InputError, match="task.json: not found"):
        load_task(tmp_path)
    (tmp_path / "task.json").write_text("{not json")
    with pytest.raises(InputError, match="not valid JSON"):
        load_task(tmp_path)
