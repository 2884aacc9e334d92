"""`aermani-place segment` and task directories whose object view has no mask."""
import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from pipeline.bench.segbench import center_click, iou
from pipeline.errors import InputError
from pipeline.task import PlacementTask, load_task, save_task


@pytest.fixture()
def task_dir(tmp_path, touching_scene):
    from pipeline.task import ObjectObservation
    s = touching_scene
    task = PlacementTask(instruction="Please put the red box on the table", scene=s.frame,
                         object=ObjectObservation(s.frame, s.masks["red_box"]), task_id="t")
    save_task(task, tmp_path / "t")
    return tmp_path / "t"


def _cli(*args):
    p = subprocess.run([sys.executable, "-m", "cli", *map(str, args)], capture_output=True, text=True, timeout=120)
    return p.returncode, p.stdout, p.stderr


def test_cli_click_writes_the_mask_and_overlay(task_dir, touching_scene, tmp_path):
    gt = touching_scene.masks["red_box"]
    u, v = center_click(gt)
    rc, out, err = _cli("segment", task_dir, "--click", f"{u},{v}", "--out", tmp_path / "m.png",
                        "--overlay", tmp_path / "o.png", "--json")
    assert rc == 0, err
    doc = json.loads(out)
    assert doc["status"] == "ok" and doc["backend"] == "tabletop" and doc["prompt"]["points"] == [[u, v]]
    m = cv2.imread(str(tmp_path / "m.png"), cv2.IMREAD_GRAYSCALE) > 0
    assert iou(m, gt) >= 0.9 and doc["mask_area_px"] == int(m.sum())
    assert cv2.imread(str(tmp_path / "o.png")).shape == (480, 640, 3)


@pytest.mark.parametrize("args,rc,status,text", [
    (["--click", "900,10"], 1, "bad_prompt", "outside the 640x480 image"),
    (["--box", "50,50,50,90"], 2, "invalid_input", "prompt.box: is empty"),
    (["--text", "red box"], 1, "bad_prompt", "sam-http"),
    (["--click", "1,1", "--backend", "nope"], 2, "invalid_input", "unknown backend 'nope'"),
])
def test_cli_bad_prompts_are_statuses(task_dir, args, rc, status, text):
    code, out, err = _cli("segment", task_dir, *args, "--json")
    assert code == rc and "Traceback" not in err
    doc = json.loads(out)
    assert doc["status"] == status and text in doc["message"]


def _strip_mask(task_dir, prompt=None, instruction=None):
    doc = json.loads((task_dir / "task.json").read_text())
    del doc["object"]["mask"]
    (task_dir / "object_mask.png").unlink()
    if prompt is not None:
        doc["object"]["prompt"] = prompt
    if instruction is not None:
        doc["instruction"] = instruction
    (task_dir / "task.json").write_text(json.dumps(doc))


def test_task_without_mask_is_segmented_on_load_from_a_stored_prompt(task_dir, touching_scene):
    gt = touching_scene.masks["red_box"]
    _strip_mask(task_dir, prompt={"points": [list(center_click(gt))]})
    t = load_task(task_dir)
    assert iou(t.object.mask, gt) >= 0.9
    assert t.object.mask_source["segmenter"] == "tabletop" and t.object.mask_source["from"] == "object.prompt"


def test_task_without_mask_or_prompt_is_refused_with_what_to_add(task_dir):
    _strip_mask(task_dir)          # the instruction names "red box": a name, which tabletop cannot use
    with pytest.raises(InputError, match=r"object.mask: is missing and the only prompt is the object's name \('red box'"):
        load_task(task_dir)
    _strip_mask_doc = json.loads((task_dir / "task.json").read_text())
    _strip_mask_doc["instruction"] = "do something over there"
    (task_dir / "task.json").write_text(json.dumps(_strip_mask_doc))
    with pytest.raises(InputError, match="no prompt can be derived"):
        load_task(task_dir)


def test_task_with_a_prompt_that_finds_nothing_is_refused(task_dir):
    _strip_mask(task_dir, prompt={"points": [[20, 460]]})     # the table
    with pytest.raises(InputError, match="object.mask: is missing and segmenting .* failed: no_object"):
        load_task(task_dir)


def test_cli_save_stores_the_mask_in_the_task(task_dir, touching_scene):
    gt = touching_scene.masks["red_box"]
    _strip_mask(task_dir)
    u, v = center_click(gt)
    rc, out, err = _cli("segment", task_dir, "--click", f"{u},{v}", "--save")
    assert rc == 0, err
    t = load_task(task_dir)
    assert t.object.mask_source is None and iou(t.object.mask, gt) >= 0.9
    assert json.loads((task_dir / "task.json").read_text())["object"]["mask_source"]["segmenter"] == "tabletop"


def test_instruction_object_names():
    from pipeline.segment.base import object_name_from_instruction as name
    assert name("Could you put the soda can on the striped mat?") == "soda can"
    assert name("The wooden block goes to the left of the red mug.") == "wooden block"
    assert name("Take the spice jar and move it onto the marble slab.") == "spice jar"
    assert name("over there") is None
