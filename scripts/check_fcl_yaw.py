"""python-fcl on the true meshes at every refined pose, yawed ones included (issue #23).

    python scripts/check_fcl_yaw.py                     # the 25 orientation tasks (seed 0, indices 100-124)
    python scripts/check_fcl_yaw.py --first 0 --n 125   # all 125 tasks of `bench generate --n 125`
    python scripts/check_fcl_yaw.py --first 0 --n 125 --sensor kinect   # ... of `--sensor kinect` (or --no-noise)

Regenerates each task with its true scene parts (the same tasks `bench generate` writes), places it
with the gt and click localizers (yaw on) and counts the refined poses whose object - turned by the
refinement's turn - collides with a true mesh (2 mm shrink, as the refinement tests)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pipeline.bench.fcl_judge import object_collides, scene_objects  # noqa: E402
from pipeline.bench.generate import GenConfig  # noqa: E402
from pipeline.bench.generate.tasks import _category_of, generate_task  # noqa: E402
from pipeline.bench.noise import StereoNoiseModel  # noqa: E402
from pipeline.bench.localizers import GTLocalizer, SimClickLocalizer  # noqa: E402
from pipeline.place import config_for_task, place_with_localization  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--first", type=int, default=100)
    ap.add_argument("--n", type=int, default=125, help="size of the task set the indices belong to")
    ap.add_argument("--last", type=int, default=None, help="last index (default n - 1)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sensor", choices=("zed", "kinect", "mixed"), default=None, help="as `bench generate --sensor`")
    ap.add_argument("--no-noise", action="store_true", help="as `bench generate --no-noise`")
    a = ap.parse_args()
    if a.no_noise and a.sensor:
        ap.error("--no-noise and --sensor exclude each other")
    cfg = GenConfig()
    if a.no_noise:
        cfg.noise = StereoNoiseModel.none()
    cfg.sensor = a.sensor
    n_pose = n_turned = 0
    bad = []
    for i in range(a.first, (a.n - 1 if a.last is None else a.last) + 1):
        parts: list = []
        task = generate_task(i, a.seed, _category_of(i, a.n), cfg=cfg, parts_out=parts)
        objs = scene_objects(parts)
        gt = task.ground_truth
        for name, loc in (("gt", GTLocalizer(task)), ("click", SimClickLocalizer(task, 3.0, 0))):
            r = place_with_localization(task.scene, task.object, loc.localize_sync(), config=config_for_task(task),
                                        instruction=task.instruction)
            if r.refinement is None:
                continue
            n_pose += 1
            turn = r.refinement.turn_deg
            n_turned += abs(turn) > 0
            if object_collides(objs, gt["object_shape"], gt["object_size_m"], r.p_star_world, turn):
                bad.append((task.task_id, name, round(turn, 1)))
    print(f"{n_pose} refined poses ({n_turned} turned): {len(bad)} collide with the true meshes {bad}")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
