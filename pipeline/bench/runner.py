"""Run a localizer over a task set: localize -> place -> score, in parallel, with a progress bar.

* `gt`, `click` and `replay` are CPU-bound and local: each task is loaded, localized, placed and
  scored inside a worker process (a pool of `workers` processes).
* every other registered backend (image-edit / pointing models) is I/O-bound: tasks are localized
  concurrently on an asyncio loop (`concurrency` calls in flight), each edited image is saved as
  `<out>/replay/<name>/<task_id>.png` for offline re-scoring, and the placement stages then run in
  the process pool.
"""
from __future__ import annotations

import asyncio
import json
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import multiprocessing as mp
import numpy as np

from ..errors import InputError, Status
from ..localize.base import LocalizationResult
from ..task import TASK_FILE, PlacementTask, load_task
from .localizers import GTLocalizer, SimClickLocalizer
from .generate.orientation import axis_error_deg
from .metrics import in_region, pe_cm

LOCAL_LOCALIZERS = ("gt", "click", "replay")


@dataclass
class RunSpec:
    localizer: str                                   # registry name, or gt / click
    label: str | None = None                         # method name in the report (default: localizer)
    config: dict[str, Any] = field(default_factory=dict)   # backend kwargs (replay: folder=...)
    sigma_px: float = 3.0                            # click
    seed: int = 0                                    # click
    yaw: bool = True                                 # refinement may turn the object (RefineConfig.yaw)

    @property
    def name(self) -> str:
        return self.label or (self.localizer if self.yaw else f"{self.localizer} (yaw off)")


def list_tasks(tasks_dir: str | Path) -> list[Path]:
    root = Path(tasks_dir)
    idx = root / "index.json"
    if idx.is_file():
        doc = json.loads(idx.read_text())
        dirs = [root / t["task_id"] for t in doc.get("tasks", [])]
        dirs = [d for d in dirs if (d / TASK_FILE).is_file()]
        if dirs:
            return dirs
    if (root / TASK_FILE).is_file():
        return [root]
    dirs = sorted(p.parent for p in root.glob(f"*/{TASK_FILE}"))
    if not dirs:
        raise InputError("tasks_dir", f"no task directories (*/task.json) in {root}")
    return dirs


def _loc_from_json(d: dict) -> LocalizationResult:
    return LocalizationResult(pixel=None if d.get("pixel") is None else tuple(d["pixel"]), status=Status(d["status"]),
                              backend=d.get("backend", "?"), model_id=d.get("model_id"), message=d.get("message", ""),
                              timings_ms=d.get("timings_ms", {}), evidence={})


def localize_local(task: PlacementTask, spec: RunSpec) -> LocalizationResult:
    if spec.localizer == "gt":
        return GTLocalizer(task).localize_sync()
    if spec.localizer == "click":
        return SimClickLocalizer(task, spec.sigma_px, spec.seed).localize_sync()
    from ..localize.base import get_localizer
    loc = get_localizer(spec.localizer, **spec.config)
    return asyncio.run(loc.localize(task.scene.color, task.instruction, task_id=task.task_id))


def _loc_ms(loc: LocalizationResult) -> float:
    t = loc.timings_ms or {}
    return float(t.get("total", sum(float(v) for v in t.values())))


def score(task: PlacementTask, loc: LocalizationResult, res, method: str) -> dict[str, Any]:
    """One results.jsonl row."""
    gt = task.ground_truth or {}
    p_gt = task.p_gt_world
    p_star = None if res is None or res.p_star_world is None else np.asarray(res.p_star_world, float)
    pe = pe_cm(p_star, p_gt)
    gpx = gt.get("pixel")
    timings = dict(res.timings_ms) if res is not None else {}
    lms = _loc_ms(loc)
    timings["localize"] = timings.get("localize", 0.0) + lms
    timings["total"] = timings.get("total", 0.0) + lms
    px = loc.pixel if loc.pixel is not None else (None if res is None else res.pixel)
    r3 = lambda a: None if a is None else [round(float(x), 5) for x in a]  # noqa: E731
    return {
        "task_id": task.task_id, "category": task.category, "localizer": method,
        "status": str(res.status if res is not None else loc.status),
        "stage": None if res is None else res.stage, "loc_status": str(loc.status),
        "message": (res.message if res is not None else loc.message)[:300],
        "pixel": None if px is None else [round(float(px[0]), 2), round(float(px[1]), 2)],
        "gt_pixel": gpx,
        "pixel_err_px": None if (px is None or gpx is None) else round(float(np.hypot(px[0] - gpx[0], px[1] - gpx[1])), 3),
        "p_star_world": r3(p_star), "p_init_world": r3(None if res is None else res.p_init_world),
        "p_gt_world": r3(p_gt),
        "pe_cm": None if pe is None else round(pe, 4),
        "pe_xy_cm": None if p_star is None else round(float(np.linalg.norm(p_star[:2] - p_gt[:2]) * 100), 4),
        "pe_z_cm": None if p_star is None else round(float((p_star[2] - p_gt[2]) * 100), 4),
        "in_region": in_region(p_star, gt.get("region")),
        "timings_ms": {k: round(float(v), 3) for k, v in timings.items()},
        "camera": gt.get("camera"),
    } | yaw_fields(res, gt.get("region"))


def yaw_fields(res, region: dict | None) -> dict[str, Any]:
    """The row's yaw columns, for a task whose region names allowed yaws (the orientation category)."""
    if not region or "allowed_axis_deg" not in region:
        return {}
    rf = None if res is None else res.refinement
    if rf is None:
        return {"yaw_deg": None, "turn_deg": None, "object_axis_deg": None, "yaw_err_deg": None, "yaw_ok": False}
    turn = float(rf.turn_deg)
    axis = (float(region.get("object_axis_held_deg", 0.0)) + turn) % 180.0
    return {"yaw_deg": None if rf.yaw_deg is None else round(float(rf.yaw_deg), 3), "turn_deg": round(turn, 3),
            "object_axis_deg": round(axis, 3), "yaw_err_deg": round(axis_error_deg(axis, region["allowed_axis_deg"]), 3),
            "axis_dev_deg": round(abs((axis - float(region["axis_deg"]) + 90.0) % 180.0 - 90.0), 3),
            "yaw_ok": axis_error_deg(axis, region["allowed_axis_deg"]) == 0.0}


def _place(task: PlacementTask, loc: LocalizationResult, yaw: bool = True):
    from dataclasses import replace
    from ..place import PlaceConfig, config_for_task, place_with_localization
    cfg = PlaceConfig() if yaw else replace(PlaceConfig(), refine=replace(PlaceConfig().refine, yaw=False))
    return place_with_localization(task.scene, task.object, loc, config=config_for_task(task, cfg),
                                  instruction=task.instruction)


def _work_local(args) -> dict:
    task_dir, spec = args
    task = load_task(task_dir)
    try:
        loc = localize_local(task, spec)
    except InputError as e:
        loc = LocalizationResult(None, Status.INVALID_INPUT, spec.localizer, message=str(e))
    res = _place(task, loc, spec.yaw)
    return score(task, loc, res, spec.name)


def _work_place(args) -> dict:
    task_dir, loc_doc, method, yaw = args
    task = load_task(task_dir)
    loc = _loc_from_json(loc_doc)
    return score(task, loc, _place(task, loc, yaw), method)


def _pool(workers: int) -> ProcessPoolExecutor | None:
    if workers <= 1:
        return None
    return ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"))


def run_benchmark(tasks_dir: str | Path, spec: RunSpec, out_dir: str | Path | None = None, workers: int | None = None,
                  concurrency: int = 8, progress: bool = True, limit: int | None = None) -> tuple[list[dict], dict]:
    """Rows (one per task, in task order) and run metadata (wall time, settings)."""
    dirs = list_tasks(tasks_dir)[: limit or None]
    workers = workers if workers is not None else min(2, os.cpu_count() or 1)
    t0 = time.perf_counter()
    if spec.localizer in LOCAL_LOCALIZERS:
        rows = _run_local(dirs, spec, workers, progress)
    else:
        rows = asyncio.run(_run_remote(dirs, spec, out_dir, workers, concurrency, progress))
    wall = time.perf_counter() - t0
    meta = {"localizer": spec.localizer, "name": spec.name, "tasks_dir": str(tasks_dir), "n": len(rows),
            "wall_s": round(wall, 3), "workers": workers, "concurrency": concurrency,
            "config": {k: str(v) for k, v in spec.config.items()},
            "sigma_px": spec.sigma_px if spec.localizer == "click" else None, "seed": spec.seed, "yaw": spec.yaw,
            "cpu_count": os.cpu_count(), "finished_at": time.strftime("%Y-%m-%dT%H:%M:%S")}
    return rows, meta


def _bar(total: int, on: bool, desc: str):
    from tqdm import tqdm
    return tqdm(total=total, desc=desc, unit="task", disable=not on)


def _run_local(dirs: list[Path], spec: RunSpec, workers: int, progress: bool) -> list[dict]:
    jobs = [(str(d), spec) for d in dirs]
    bar = _bar(len(jobs), progress, spec.name)
    pool = _pool(workers) if len(jobs) > 4 else None
    rows = []
    try:
        it = pool.map(_work_local, jobs, chunksize=2) if pool else map(_work_local, jobs)
        for r in it:
            rows.append(r)
            bar.update(1)
    finally:
        bar.close()
        if pool:
            pool.shutdown()
    return rows


async def _run_remote(dirs: list[Path], spec: RunSpec, out_dir, workers: int, concurrency: int,
                      progress: bool) -> list[dict]:
    from ..localize.base import get_localizer
    localizer = get_localizer(spec.localizer, **spec.config)
    replay_dir = Path(out_dir) / "replay" / spec.name if out_dir else None
    sem = asyncio.Semaphore(max(1, concurrency))
    pool = _pool(workers)
    loop = asyncio.get_running_loop()
    bar = _bar(len(dirs), progress, spec.name)

    async def one(d: Path) -> dict:
        task = await asyncio.to_thread(load_task, d)
        async with sem:
            t0 = time.perf_counter()
            try:
                loc = await localizer.localize(task.scene.color, task.instruction, task_id=task.task_id)
            except InputError as e:
                loc = LocalizationResult(None, Status.INVALID_INPUT, spec.localizer, message=str(e))
            except Exception as e:  # a backend bug must not stop a 100-task run; it is on record
                loc = LocalizationResult(None, Status.EDITOR_ERROR, spec.localizer, message=f"{type(e).__name__}: {e}")
            if not loc.timings_ms:
                loc.timings_ms = {"total": (time.perf_counter() - t0) * 1e3}
        if replay_dir is not None:
            try:
                from ..localize.editors.replay import save_replay
                await asyncio.to_thread(save_replay, loc, replay_dir, task.task_id)
            except (ImportError, InputError, OSError):
                pass
        doc = loc.to_json()
        args = (str(d), doc, spec.name, spec.yaw)
        r = await loop.run_in_executor(pool, _work_place, args) if pool else _work_place(args)
        bar.update(1)
        return r

    try:
        return list(await asyncio.gather(*(one(d) for d in dirs)))
    finally:
        bar.close()
        if pool:
            pool.shutdown()
