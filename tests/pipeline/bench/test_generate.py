import hashlib
import json

import numpy as np

from pipeline.bench.generate import CATEGORIES, GenConfig, generate_task, generate_tasks
from pipeline.bench.noise import StereoNoiseModel
from pipeline.geometry import project_world
from pipeline.task import load_task


def _digest(root):
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        if p.is_file() and p.name != "index.json":
            h.update(p.relative_to(root).as_posix().encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def test_generation_is_deterministic_for_a_seed(tmp_path, tiny_set):
    cfg = GenConfig(width=320, height=240, border_px=20)
    again = tmp_path / "again"
    generate_tasks(again, n=4, seed=0, cfg=cfg, workers=1)
    assert _digest(again) == _digest(tiny_set)
    other = generate_task(0, 1, "direct_surface", cfg)
    first = load_task(tiny_set / "000-direct_surface")
    assert not np.array_equal(other.scene.color, first.scene.color)


def test_tasks_cover_categories_and_ground_truth_is_consistent(tiny_set):
    idx = json.loads((tiny_set / "index.json").read_text())
    assert [t["category"] for t in idx["tasks"]] == list(CATEGORIES)
    assert idx["config"]["noise"]["baseline_m"] == 0.12
    seen = 0
    for t in idx["tasks"]:
        task = load_task(tiny_set / t["task_id"])
        gt = task.ground_truth
        assert task.instruction and task.object is not None and task.object.mask.any()
        uv, z = project_world(task.p_gt_world[None], task.scene.intrinsics, task.scene.T_world_cam)
        assert np.allclose(uv[0], gt["pixel"], atol=0.01)
        # the GT pixel sees the surface P_GT lies on (depth within noise of the point's depth)
        # (a hole there is possible - the noise model drops readings - but not at most of them)
        d = task.scene.depth_m[int(round(gt["pixel"][1])), int(round(gt["pixel"][0]))]
        assert d == 0 or abs(d - z[0]) < 0.05
        seen += int(d > 0)
        assert gt["region"]["type"] in ("box_xy", "disk_xy")
        assert 1.0 <= gt["camera"]["distance_m"] <= 2.5
    assert seen >= len(idx["tasks"]) - 1, f"only {seen} of {len(idx['tasks'])} ground-truth pixels have a depth reading"


def test_instructions_are_varied():
    cfg = GenConfig(width=160, height=120, border_px=10)
    texts = {generate_task(i, 3, "semantic_disambiguation", cfg).instruction.split(" ")[0] for i in range(6)}
    assert len(texts) >= 3


def test_noise_model_grows_with_distance_and_makes_holes():
    m = StereoNoiseModel()
    assert m.sigma_z_m(2.0, 881) / m.sigma_z_m(1.0, 881) == np.float64(4.0)
    rng = np.random.default_rng(0)
    z = np.full((120, 160), 2.0, np.float32)
    z[:, 80:] = 1.0                              # a depth edge
    color = np.full((120, 160, 3), 128, np.uint8)
    color[:10] = 5                               # a dark band
    out = m.apply(z, rng, focal_px=400.0, color=color)
    assert np.mean(out[:10] == 0) > 0.3           # dark pixels lose readings
    edge = out[:, 78:82]
    assert np.any((edge > 1.05) & (edge < 1.95))  # flying (mixed) pixels at the discontinuity
    flat = out[20:, 10:60]
    flat = flat[flat > 0]
    assert 0 < np.std(flat) < 0.05
    clean = StereoNoiseModel.none().apply(z, rng, focal_px=400.0, color=color)
    assert np.array_equal(clean, z)
