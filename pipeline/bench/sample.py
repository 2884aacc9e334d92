"""A small generated placement task (table, red bin, blue tray, a battery-sized box to place).

Used by `aermani-place sample-task` and the tests; the benchmark generator builds richer scenes.
"""
from __future__ import annotations

import numpy as np

from ..geometry import CameraIntrinsics, look_at
from ..task import ObjectObservation, PlacementTask
from ..geometry import RGBDFrame
from .render import Part, SceneRenderer, box, checker, open_bin

TABLE_Z = 0.75


def sample_scene_parts() -> list[Part]:
    parts = [
        box("floor", (-3, -3, -0.02), (4, 3, 0.0), (0.45, 0.45, 0.47), texture=checker(0.5, (0.42, 0.42, 0.44), (0.5, 0.5, 0.52))),
        box("table", (1.1, -0.6, 0.0), (2.1, 0.6, TABLE_Z), (0.62, 0.47, 0.3), role="surface"),
    ]
    parts += open_bin("red_bin", (1.55, 0.28), TABLE_Z, (0.30, 0.26), 0.12, 0.012, (0.8, 0.1, 0.1), role="target")
    parts += open_bin("blue_tray", (1.55, -0.28), TABLE_Z, (0.30, 0.22), 0.04, 0.01, (0.15, 0.3, 0.8))
    return parts


def object_parts(size=(0.05, 0.08, 0.035), at=(-1.5, 0.0)) -> list[Part]:
    """The held object alone on a pedestal, for its own pre-grasp RGB-D view."""
    sx, sy, sz = size
    x, y = at
    return [
        box("floor", (-3, -3, -0.02), (4, 3, 0.0), (0.45, 0.45, 0.47)),
        box("pedestal", (x - 0.15, y - 0.15, 0.0), (x + 0.15, y + 0.15, 0.30), (0.3, 0.3, 0.3)),
        box("battery", (x - sx / 2, y - sy / 2, 0.30), (x + sx / 2, y + sy / 2, 0.30 + sz), (0.95, 0.8, 0.1), role="object"),
    ]


def make_sample_task(width: int = 640, height: int = 480, task_id: str = "sample-0000") -> PlacementTask:
    f = 0.9 * width  # ~58 degree horizontal field of view
    intr = CameraIntrinsics(fx=f, fy=f, cx=(width - 1) / 2, cy=(height - 1) / 2, width=width, height=height)
    T_world_cam = look_at(eye=(0.75, 0.0, 1.85), target=(1.6, 0.0, TABLE_Z))
    parts = sample_scene_parts()
    scene_r = SceneRenderer(parts).render(intr, T_world_cam)
    scene = RGBDFrame(scene_r.color, scene_r.depth_m, intr, T_world_cam, name="scene")

    oparts = object_parts()
    T_world_ocam = look_at(eye=(-1.5 - 0.25, 0.05, 0.75), target=(-1.5, 0.0, 0.31))
    o_r = SceneRenderer(oparts).render(intr, T_world_ocam)
    mask = o_r.part_id == len(oparts) - 1
    obj = ObjectObservation(RGBDFrame(o_r.color, o_r.depth_m, intr, T_world_ocam, name="object"), mask)

    bin_part = next(p for p in parts if p.name == "red_bin.floor")
    x0, y0, x1, y1, zf = bin_part.tags["interior"]
    gt = {"p_world": [round((x0 + x1) / 2, 4), round((y0 + y1) / 2, 4), round(zf, 4)],
          "region": {"type": "box_xy", "xmin": x0, "ymin": y0, "xmax": x1, "ymax": y1, "z": zf},
          "object_size_m": [0.05, 0.08, 0.035]}
    return PlacementTask(instruction="place the battery in the red bin", scene=scene, object=obj,
                         category="direct_surface", ground_truth=gt, task_id=task_id)
