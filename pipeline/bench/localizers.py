"""Bench-only localizers that need the task's ground truth: `gt` and simulated User-Click.

* GTLocalizer: the projection of P_GT into the scene camera (the upper bound of the geometric
  pipeline: every remaining error comes from depth noise, grounding, refinement).
* SimClickLocalizer: the GT pixel plus isotropic Gaussian operator noise (sigma in px), the
  paper's User-Click baseline. The noise is drawn from an RNG seeded by (seed, task_id), so a
  run is reproducible and independent of task order or parallelism.
"""
from __future__ import annotations

import time
import zlib
from typing import Any

import numpy as np

from ..errors import InputError, Status
from ..geometry import project_world
from ..localize.base import LocalizationResult
from ..task import PlacementTask

BENCH_LOCALIZERS = ("gt", "click")


def gt_pixel(task: PlacementTask) -> tuple[float, float]:
    """Projection of P_GT into the scene camera (recomputed, not read from the stored pixel)."""
    p = task.p_gt_world
    if p is None:
        raise InputError("ground_truth.p_world", f"task {task.task_id} has no ground truth")
    uv, z = project_world(p[None], task.scene.intrinsics, task.scene.T_world_cam)
    if not z[0] > 0:
        raise InputError("ground_truth.p_world", f"task {task.task_id}: P_GT is behind the scene camera")
    return float(uv[0, 0]), float(uv[0, 1])


class GTLocalizer:
    name = "gt"

    def __init__(self, task: PlacementTask):
        self.task = task

    async def localize(self, image_rgb: np.ndarray, instruction: str, **context: Any) -> LocalizationResult:
        return self.localize_sync()

    def localize_sync(self) -> LocalizationResult:
        t0 = time.perf_counter()
        u, v = gt_pixel(self.task)
        return LocalizationResult((u, v), Status.OK, self.name, message="projection of P_GT",
                                  timings_ms={"total": (time.perf_counter() - t0) * 1e3})


def task_rng(seed: int, task_id: str) -> np.random.Generator:
    return np.random.default_rng([int(seed), zlib.crc32(str(task_id).encode())])


class SimClickLocalizer:
    name = "click"

    def __init__(self, task: PlacementTask, sigma_px: float = 3.0, seed: int = 0):
        if not (np.isfinite(sigma_px) and sigma_px >= 0):
            raise InputError("click.sigma_px", f"must be >= 0, got {sigma_px!r}")
        self.task, self.sigma_px, self.seed = task, float(sigma_px), int(seed)

    async def localize(self, image_rgb: np.ndarray, instruction: str, **context: Any) -> LocalizationResult:
        return self.localize_sync()

    def localize_sync(self) -> LocalizationResult:
        t0 = time.perf_counter()
        u, v = gt_pixel(self.task)
        du, dv = task_rng(self.seed, self.task.task_id).normal(0.0, self.sigma_px, 2)
        w, h = self.task.scene.width, self.task.scene.height
        uc, vc = float(np.clip(u + du, 0, w - 1)), float(np.clip(v + dv, 0, h - 1))
        return LocalizationResult((uc, vc), Status.OK, self.name,
                                  message=f"simulated operator click, sigma {self.sigma_px:g} px",
                                  timings_ms={"total": (time.perf_counter() - t0) * 1e3},
                                  evidence={"noise_px": [round(float(du), 3), round(float(dv), 3)]})
