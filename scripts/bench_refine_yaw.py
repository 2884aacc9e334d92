#!/usr/bin/env python
"""Refinement with the yaw search (issue #23) vs without, at 1280x720, taking turns call by call.

    python scripts/bench_refine_yaw.py [--runs 15] [--tasks DIR]

Two sets of generated tasks (seed 0), refined from their ground-truth pixel:
  * held fits  - today's categories (tasks 0, 25, 50, 75 and their neighbours): the object fits at
                 the marker at its held yaw, so the yaw search never starts;
  * orientation - tasks 100-124: the yaw search runs (the translation-only refinement searches
                 laterally there and mostly finds nothing: its time is what a miss costs).
Prints p50 / p90 ms of refine_with_yaw (yaw on) and refine (yaw off) per set, their ratio of p50s,
and the host reference workload of scripts/bench_pipeline.py (compare figures only within a run)."""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_pipeline import host_reference_ms  # noqa: E402
from pipeline.bench.generate.tasks import _category_of, generate_task  # noqa: E402
from pipeline.errors import StageFailure  # noqa: E402
from pipeline.ground import ground_pixel  # noqa: E402
from pipeline.objects import object_geometry  # noqa: E402
from pipeline.geometry import project_world  # noqa: E402
from pipeline.refine import RefineConfig, refine  # noqa: E402
from pipeline.refine_yaw import refine_with_yaw  # noqa: E402
from pipeline.scene_model import build_scene_model  # noqa: E402

SETS = {"held fits": [0, 1, 2, 25, 26, 27, 50, 51, 52, 75, 76, 77], "orientation": list(range(100, 125))}


def _prepared(index: int, tasks_dir: Path | None):
    if tasks_dir is not None:
        from pipeline.task import load_task
        task = load_task(next(tasks_dir.glob(f"{index:03d}-*")))
    else:
        task = generate_task(index, 0, _category_of(index, 125))
    uv, _ = project_world(task.p_gt_world, task.scene.intrinsics, task.scene.T_world_cam)
    g = ground_pixel(task.scene, (uv[0, 0], uv[0, 1]))
    return task, g, object_geometry(task.object), build_scene_model(task.scene)


def _time(fn) -> float:
    t0 = time.perf_counter()
    try:
        fn()
    except StageFailure:
        pass
    return (time.perf_counter() - t0) * 1e3


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=15)
    ap.add_argument("--tasks", type=Path, default=None, help="a `bench generate --n 125` folder (else generated here)")
    a = ap.parse_args()
    off = replace(RefineConfig(), yaw=False)
    print(f"refinement at 1280x720, {a.runs} rounds, yaw on / off taking turns; host reference {host_reference_ms():.1f} ms")
    for name, idx in SETS.items():
        prep = [_prepared(i, a.tasks) for i in idx]
        on_ms, off_ms = [], []
        for _ in range(a.runs):
            for task, g, og, hm in prep:
                on_ms.append(_time(lambda: refine_with_yaw(og, g.p_init_world, hm, noise_m=g.noise_m,
                                                           instruction=task.instruction)))
                off_ms.append(_time(lambda: refine(og, g.p_init_world, hm, off, noise_m=g.noise_m)))
        p = lambda xs, q: float(np.percentile(xs, q))  # noqa: E731
        print(f"  {name:12s} ({len(idx)} tasks): yaw on p50 {p(on_ms, 50):.2f} ms (p90 {p(on_ms, 90):.2f}), "
              f"yaw off p50 {p(off_ms, 50):.2f} ms (p90 {p(off_ms, 90):.2f}); ratio of p50s {p(on_ms, 50) / p(off_ms, 50):.2f}x")
    print(f"host reference now {host_reference_ms():.1f} ms")


if __name__ == "__main__":
    main()
