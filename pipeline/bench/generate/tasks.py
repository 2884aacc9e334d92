"""Building and writing tasks: one task from its own RNG stream, and a whole set with its index."""
from __future__ import annotations

import json
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict
from pathlib import Path

import numpy as np

from ...geometry import look_at, project_world
from ...task import PlacementTask, save_task
from ..render import SceneRenderer
from ..shapes import footprint_radius
from .categories import BUILDERS
from .config import CATEGORIES, GENERATOR_VERSION, HELD_OBJECTS, GenConfig
from .layout import Layout
from .orientation import GOAL_CLEARANCE_M, ORIENT_OBJECTS, ORIENTATION
from .views import _in_image, check_goal, held_object_view, noisy_frame, sample_camera
from .wording import instruction_text

def generate_task(index: int, seed: int, category: str, cfg: GenConfig | None = None,
                  parts_out: list | None = None) -> PlacementTask:
    """parts_out, when given, receives the scene's true parts (the python-fcl judge's meshes)."""
    cfg = cfg or GenConfig()
    rng = np.random.default_rng([seed, index])
    intr = cfg.intrinsics()
    objects = ORIENT_OBJECTS if category == ORIENTATION else HELD_OBJECTS
    held = objects[int(rng.integers(len(objects)))]
    name, shape, size, _ = held
    reasons: dict[str, int] = {}
    for attempt in range(cfg.layout_tries):
        L = Layout(rng)
        resolver = BUILDERS[category](L, held, rng, intr)
        if resolver is None:
            reasons["layout"] = reasons.get("layout", 0) + 1
            continue
        renderer = SceneRenderer(L.parts)
        aim_goal = resolver(look_at((2.0, 0.0, 2.5), (0.0, 0.0, L.table_z)))
        aim = aim_goal.look_at if aim_goal is not None else np.array([0.0, 0.0, L.table_z])
        for _ in range(cfg.camera_tries):
            T, cam_info = sample_camera(rng, aim, cfg)
            goal = resolver(T)
            if goal is None:
                reasons["resolve"] = reasons.get("resolve", 0) + 1
                continue
            uv, z = project_world(goal.p_gt[None], intr, T)
            if not _in_image(uv, z, cfg, cfg.border_px):
                reasons["out_of_image"] = reasons.get("out_of_image", 0) + 1
                continue
            if goal.must_see:
                uv2, z2 = project_world(np.array(goal.must_see), intr, T)
                if not _in_image(uv2, z2, cfg, 10):
                    reasons["context_out_of_image"] = reasons.get("context_out_of_image", 0) + 1
                    continue
            turned = goal.yaw_deg is not None
            why = check_goal(renderer, goal.p_gt, shape, size, T[:3, 3], GOAL_CLEARANCE_M if turned else cfg.clearance_m,
                             goal.yaw_deg)
            if why is not None:
                reasons[why] = reasons.get(why, 0) + 1
                continue
            sensor, scene_noise = cfg.scene_sensor(index)
            scene, _ = noisy_frame(renderer, intr, T, scene_noise, rng, "scene")
            u, v = float(uv[0, 0]), float(uv[0, 1])
            d = scene.depth_m[int(round(v)), int(round(u))]
            obj = held_object_view(held, rng, cfg, intr)
            if parts_out is not None:
                parts_out.extend(L.parts)
            gt = {"p_world": [round(float(x), 5) for x in goal.p_gt], "pixel": [round(u, 2), round(v, 2)],
                  "region": goal.region, "target": goal.target, "object_name": name, "object_shape": shape,
                  "object_size_m": list(size), "footprint_radius_m": round(footprint_radius(shape, size), 4),
                  "camera": cam_info, "has_green_object": L.has_green,
                  "depth_at_pixel_m": round(float(d), 4), "generator": {"version": GENERATOR_VERSION, "seed": seed,
                                                                         "index": index, "attempts": attempt + 1}}
            return PlacementTask(instruction=instruction_text(rng, name, goal.prep), scene=scene, object=obj,
                                 category=category, ground_truth=gt, task_id=f"{index:03d}-{category}", sensor=sensor)
    raise RuntimeError(f"task {index} ({category}): no valid layout/camera after {cfg.layout_tries} layouts: {reasons}")


def _category_of(index: int, n: int) -> str:
    """Today's 100 (n/4 per category in blocks) first; beyond 100 tasks, the rest are `orientation`."""
    if n > 100:
        return _category_of(index, 100) if index < 100 else ORIENTATION
    per = max(1, n // len(CATEGORIES))
    return CATEGORIES[min(index // per, len(CATEGORIES) - 1)] if n >= len(CATEGORIES) else CATEGORIES[index % len(CATEGORIES)]


def _build_and_save(args) -> dict:
    index, seed, category, out_dir, cfg = args
    t0 = time.perf_counter()
    task = generate_task(index, seed, category, cfg)
    save_task(task, Path(out_dir) / task.task_id)
    return {"task_id": task.task_id, "category": category, "instruction": task.instruction,
            "build_s": round(time.perf_counter() - t0, 3)}


def generate_tasks(out_dir: str | Path, n: int = 100, seed: int = 0, cfg: GenConfig | None = None,
                   workers: int = 1, progress: bool = False, categories: list[str] | None = None) -> dict:
    """Write n tasks + index.json into out_dir; returns the index."""
    cfg = cfg or GenConfig()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cats = categories or [_category_of(i, n) for i in range(n)]
    jobs = [(i, seed, cats[i], str(out), cfg) for i in range(n)]
    t0 = time.perf_counter()
    if workers > 1:
        with ProcessPoolExecutor(workers) as ex:
            it = ex.map(_build_and_save, jobs)
            rows = list(_maybe_tqdm(it, progress, n, "generate"))
    else:
        rows = [r for r in _maybe_tqdm(map(_build_and_save, jobs), progress, n, "generate")]
    index = {"generator_version": GENERATOR_VERSION, "seed": seed, "n": n,
             "categories": {c: sum(1 for r in rows if r["category"] == c) for c in CATEGORIES}
             | ({ORIENTATION: n_orient} if (n_orient := sum(r["category"] == ORIENTATION for r in rows)) else {}),
             "config": _cfg_dict(cfg), "tasks": [{k: r[k] for k in ("task_id", "category", "instruction")} for r in rows],
             "build_s": round(time.perf_counter() - t0, 2)}
    (out / "index.json").write_text(json.dumps(index, indent=1))
    return index


def _cfg_dict(cfg: GenConfig) -> dict:
    d = asdict(cfg)
    d["noise"] = cfg.noise.to_dict()
    if cfg.sensor is None:       # today's index: no sensor keys
        d.pop("sensor"), d.pop("structured_light")
    else:
        d["structured_light"] = cfg.structured_light.to_dict()
    return d


def _maybe_tqdm(it, on: bool, total: int, desc: str):
    if not on:
        return it
    from tqdm import tqdm
    return tqdm(it, total=total, desc=desc, unit="task")
