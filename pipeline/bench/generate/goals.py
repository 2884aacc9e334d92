"""Where the held object should rest (P_GT), its tolerance region, and what the camera must see."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .layout import Item

@dataclass
class Goal:
    p_gt: np.ndarray                   # object base point where it should rest (world)
    prep: str                          # "in the left blue tray"
    region: dict
    target: dict
    look_at: np.ndarray                # where the camera aims (roughly)
    must_see: list = field(default_factory=list)   # world points that must project in-image (context)
    yaw_deg: float | None = None       # the object's long axis there (orientation tasks); None = as held


Resolver = Callable[[np.ndarray], Goal | None]   # T_world_cam -> goal (or None: camera unsuitable)


def _rect_region(rect, z, hx, hy, **extra) -> dict:
    x0, y0, x1, y1 = rect
    return {"type": "box_xy", "xmin": round(x0 + hx, 4), "ymin": round(y0 + hy, 4), "xmax": round(x1 - hx, 4),
            "ymax": round(y1 - hy, 4), "z": round(float(z), 4), "note": "the object's base centre must lie inside", **extra}


def _surface_goal(it: Item, hx, hy, prep, rng, jitter=True) -> Goal:
    x0, y0, x1, y1 = it.surface["rect"]
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    z = it.surface["z"]
    p = np.array([cx, cy, z])
    return Goal(p, prep, _rect_region(it.surface["rect"], z, hx, hy),
                {"name": it.name, "kind": it.kind, "desc": it.desc}, np.array([cx, cy, z]))



def _container_goal(it: Item, hx, hy, prep, same, mode, extra_see=()) -> Goal:
    g = _surface_goal(it, hx, hy, prep, None)
    g.target.update({"disambiguation": mode, "n_candidates": len(same)})
    g.must_see = [np.array([*s.center, s.surface["z"]]) for s in same] + list(extra_see)
    g.look_at = np.mean([np.array([*s.center, s.surface["z"]]) for s in same], axis=0)
    return g
