"""More scene parts for the benchmark: tables with legs, shelves, mugs, bottles, mats, textured
cylinders. All build on render.Part / render.box (world coordinates, z up, metres)."""
from __future__ import annotations

import numpy as np
import open3d as o3d

from .render import Part, Texture, box


def textured_cylinder(name: str, center_xy, z0: float, radius: float, height: float, color,
                      texture: Texture | None = None, resolution: int = 32, **tags) -> Part:
    m = o3d.geometry.TriangleMesh.create_cylinder(radius=radius, height=height, resolution=resolution, split=1)
    m.translate((center_xy[0], center_xy[1], z0 + height / 2))
    return Part(name, m, tuple(color), texture, dict(tags))


def table(name: str, center_xy, size_xy, height: float, color, texture: Texture | None = None,
          top_thickness: float = 0.04, leg: float = 0.05, leg_color=None, **tags) -> list[Part]:
    cx, cy = center_xy
    sx, sy = size_xy
    x0, x1, y0, y1 = cx - sx / 2, cx + sx / 2, cy - sy / 2, cy + sy / 2
    lc = leg_color or tuple(0.7 * c for c in color)
    parts = [box(f"{name}.top", (x0, y0, height - top_thickness), (x1, y1, height), color, texture, **tags)]
    for i, (lx, ly) in enumerate([(x0 + 0.03, y0 + 0.03), (x1 - 0.03 - leg, y0 + 0.03),
                                  (x0 + 0.03, y1 - 0.03 - leg), (x1 - 0.03 - leg, y1 - 0.03 - leg)]):
        parts.append(box(f"{name}.leg{i}", (lx, ly, 0.0), (lx + leg, ly + leg, height - top_thickness), lc))
    return parts


def shelf(name: str, center_xy, size_xy, height: float, n_boards: int, color, board: float = 0.02,
          **tags) -> list[Part]:
    """An open shelf unit on the floor: two side panels, n boards (the last one is the top)."""
    cx, cy = center_xy
    sx, sy = size_xy
    x0, x1, y0, y1 = cx - sx / 2, cx + sx / 2, cy - sy / 2, cy + sy / 2
    parts = [box(f"{name}.side0", (x0, y0, 0.0), (x0 + board, y1, height), color),
             box(f"{name}.side1", (x1 - board, y0, 0.0), (x1, y1, height), color),
             box(f"{name}.back", (x0, y1 - board, 0.0), (x1, y1, height), color)]
    for i in range(n_boards):
        z = 0.05 + (height - 0.05) * (i + 1) / n_boards
        parts.append(box(f"{name}.board{i}", (x0, y0, z - board), (x1, y1, z), color, **tags))
    return parts


def mug(name: str, center_xy, z0: float, radius: float, height: float, color, **tags) -> list[Part]:
    cx, cy = center_xy
    t = 0.012
    return [textured_cylinder(f"{name}.body", center_xy, z0, radius, height, color, **tags),
            box(f"{name}.handle", (cx + radius - 0.004, cy - t / 2, z0 + 0.25 * height),
                (cx + radius + 0.025, cy + t / 2, z0 + 0.8 * height), color, **tags)]


def bottle(name: str, center_xy, z0: float, radius: float, height: float, color, **tags) -> list[Part]:
    body_h = 0.7 * height
    return [textured_cylinder(f"{name}.body", center_xy, z0, radius, body_h, color, **tags),
            textured_cylinder(f"{name}.neck", center_xy, z0 + body_h, 0.4 * radius, height - body_h, color, **tags)]


def mat(name: str, rect, z0: float, thickness: float, color, texture: Texture | None = None, **tags) -> Part:
    x0, y0, x1, y1 = rect
    return box(name, (x0, y0, z0), (x1, y1, z0 + thickness), color, texture, **tags)


def pedestal_scene(obj_parts: list[Part], at_xy, top_z: float, floor_color=(0.45, 0.45, 0.47)) -> list[Part]:
    """The held object alone on a pedestal (its own pre-grasp view). Object parts come last."""
    x, y = at_xy
    return [box("floor", (x - 3, y - 3, -0.02), (x + 3, y + 3, 0.0), floor_color),
            box("pedestal", (x - 0.16, y - 0.16, 0.0), (x + 0.16, y + 0.16, top_z), (0.3, 0.3, 0.32))] + obj_parts


def footprint_radius(shape: str, size) -> float:
    if shape == "cyl":
        return float(size[0])
    return float(np.hypot(size[0], size[1]) / 2)


def half_extents_xy(shape: str, size) -> tuple[float, float]:
    if shape == "cyl":
        return float(size[0]), float(size[0])
    return float(size[0]) / 2, float(size[1]) / 2
