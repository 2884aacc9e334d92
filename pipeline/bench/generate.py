"""Procedural benchmark tasks in the paper's four categories, rendered to RGB-D.

`generate_tasks(out_dir, n=100, seed=0)` writes n task directories (shared task format, see
pipeline/task.py) plus `index.json`. Each task is built from its own RNG stream
(`default_rng([seed, index])`), so the set is deterministic for a seed and tasks can be built in
parallel. Categories (n/4 each by default, in blocks):

* direct_surface          "put the battery on the table" / on top of a box / on top of a shelf
* relative_positioning    "to the left of the red mug", "between the mug and the bottle"
* semantic_disambiguation "the left blue tray", "the larger red bin", "the middle tray"
* variable_texture        "on the striped mat" among checkered / polka-dot / wooden / marble ...

For every task the generator checks that P_GT (the held object's base point where it should rest)
is usable by a geometric pipeline: the object's footprint there is collision-free with clearance,
the scene camera sees the surface at P_GT and around it (no occluder), nothing is above the
footprint (a vertical top-down descent is possible), and the GT pixel lies inside the image.
Otherwise it re-samples the camera, then the layout.
"""
from __future__ import annotations

import json
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import open3d as o3d

from ..geometry import CameraIntrinsics, RGBDFrame, look_at, project_world
from ..task import ObjectObservation, PlacementTask, save_task
from .noise import StereoNoiseModel
from .render import Part, SceneRenderer, box, open_bin
from .shapes import (bottle, footprint_radius, half_extents_xy, mat, mug, pedestal_scene, shelf, table,
                     textured_cylinder)
from .textures import TEXTURE_KINDS, checker_local, make_named_texture, speckle, wood

CATEGORIES = ("direct_surface", "relative_positioning", "semantic_disambiguation", "variable_texture")
GENERATOR_VERSION = 1

COLOURS: dict[str, tuple[float, float, float]] = {
    "red": (0.8, 0.12, 0.1), "blue": (0.15, 0.3, 0.8), "yellow": (0.92, 0.8, 0.15),
    "orange": (0.95, 0.5, 0.1), "purple": (0.5, 0.25, 0.65), "white": (0.9, 0.9, 0.88),
    "grey": (0.5, 0.5, 0.52), "green": (0.15, 0.5, 0.2), "pink": (0.95, 0.55, 0.7), "black": (0.06, 0.06, 0.07),
}
TARGET_COLOURS = ("red", "blue", "yellow", "orange", "purple", "green", "grey", "white")
LIME = (0.35, 0.95, 0.2)   # a green thing already in the scene (tests the marker detector)

# held objects: name, shape, size (box: sx, sy, sz | cyl: r, h), albedo
HELD_OBJECTS = [
    ("battery", "box", (0.05, 0.08, 0.035), (0.95, 0.8, 0.1)),
    ("soda can", "cyl", (0.033, 0.12), (0.8, 0.1, 0.1)),
    ("sponge", "box", (0.09, 0.06, 0.03), (0.95, 0.9, 0.3)),
    ("wooden block", "box", (0.05, 0.05, 0.05), (0.7, 0.5, 0.3)),
    ("roll of tape", "cyl", (0.045, 0.05), (0.85, 0.85, 0.8)),
    ("small parcel", "box", (0.10, 0.07, 0.06), (0.6, 0.45, 0.3)),
    ("juice box", "box", (0.06, 0.04, 0.10), (0.9, 0.5, 0.1)),
    ("spice jar", "cyl", (0.025, 0.09), (0.55, 0.3, 0.2)),
]


@dataclass
class GenConfig:
    # ZED 2i at HD720 with the 4 mm lens option (72 deg horizontal field of view)
    width: int = 1280
    height: int = 720
    hfov_deg: float = 72.0
    distance_m: tuple[float, float] = (1.0, 2.5)
    topdown_frac: float = 0.3                # share of near top-down views
    oblique_elev_deg: tuple[float, float] = (45.0, 74.0)
    topdown_elev_deg: tuple[float, float] = (78.0, 89.5)
    border_px: int = 40                      # the GT pixel keeps this far from the image border
    clearance_m: float = 0.03                # free margin around the footprint on the support
    camera_tries: int = 30
    layout_tries: int = 30
    noise: StereoNoiseModel = field(default_factory=StereoNoiseModel)

    def intrinsics(self) -> CameraIntrinsics:
        f = (self.width / 2) / np.tan(np.deg2rad(self.hfov_deg) / 2)
        return CameraIntrinsics(fx=f, fy=f, cx=(self.width - 1) / 2, cy=(self.height - 1) / 2,
                                width=self.width, height=self.height)


# ---------------------------------------------------------------------------------------------
# layout
@dataclass
class Item:
    name: str            # unique part-name prefix
    kind: str            # mug, bottle, box, book, can, laptop, bin, tray, mat, shelf
    colour: str
    center: tuple[float, float]
    half: tuple[float, float]    # xy half extents (occupied footprint)
    top_z: float
    desc: str            # "the red mug"
    surface: dict | None = None  # where things can rest: rect [x0,y0,x1,y1], z
    extra: dict = field(default_factory=dict)


class Layout:
    def __init__(self, rng: np.random.Generator):
        self.rng = rng
        self.parts: list[Part] = []
        self.items: list[Item] = []
        self.occupied: list[tuple[float, float, float, float]] = []
        self.has_green = False
        self._build_room()

    def _build_room(self) -> None:
        rng = self.rng
        fl = (0.42, 0.42, 0.44) if rng.random() < 0.5 else (0.5, 0.44, 0.38)
        ftex = checker_local(float(rng.uniform(0.3, 0.6)), fl, tuple(min(1, c + 0.08) for c in fl)) \
            if rng.random() < 0.5 else speckle(fl, 0.25, 0.01, int(rng.integers(1e4)))
        self.parts.append(box("floor", (-4, -4, -0.02), (4, 4, 0.0), fl, ftex))
        sx, sy = float(rng.uniform(1.3, 1.9)), float(rng.uniform(0.8, 1.1))
        hz = float(rng.uniform(0.7, 0.8))
        tcol = [(0.62, 0.47, 0.3), (0.75, 0.72, 0.68), (0.55, 0.55, 0.58), (0.8, 0.78, 0.7)][int(rng.integers(4))]
        r = rng.random()
        if r < 0.35:
            ttex = wood((0.72, 0.55, 0.36), (0.55, 0.38, 0.22), float(rng.uniform(0.01, 0.02)), int(rng.integers(1e4)))
        elif r < 0.55:
            ttex = speckle(tcol, 0.2, 0.006, int(rng.integers(1e4)))
        else:
            ttex = None
        self.table_rect = (-sx / 2, -sy / 2, sx / 2, sy / 2)
        self.table_z = hz
        self.parts += table("table", (0.0, 0.0), (sx, sy), hz, tcol, ttex, role="surface")

    # -- occupancy on the table top
    def free(self, cx, cy, hx, hy, margin) -> bool:
        x0, y0, x1, y1 = self.table_rect
        if cx - hx < x0 + 0.02 or cx + hx > x1 - 0.02 or cy - hy < y0 + 0.02 or cy + hy > y1 - 0.02:
            return False
        for (a0, b0, a1, b1) in self.occupied:
            if cx + hx + margin > a0 and cx - hx - margin < a1 and cy + hy + margin > b0 and cy - hy - margin < b1:
                return False
        return True

    def find_spot(self, hx, hy, margin=0.04, tries=80, region=None) -> tuple[float, float] | None:
        x0, y0, x1, y1 = region or self.table_rect
        for _ in range(tries):
            cx = float(self.rng.uniform(x0 + hx, x1 - hx)) if x1 - x0 > 2 * hx else (x0 + x1) / 2
            cy = float(self.rng.uniform(y0 + hy, y1 - hy)) if y1 - y0 > 2 * hy else (y0 + y1) / 2
            if self.free(cx, cy, hx, hy, margin):
                return cx, cy
        return None

    def clearance(self, cx, cy, hx, hy) -> float:
        """Free distance from an xy rect to the nearest occupied rect or table edge."""
        x0, y0, x1, y1 = self.table_rect
        d = min(cx - hx - x0, x1 - cx - hx, cy - hy - y0, y1 - cy - hy)
        for (a0, b0, a1, b1) in self.occupied:
            dx = max(a0 - (cx + hx), (cx - hx) - a1, 0.0)
            dy = max(b0 - (cy + hy), (cy - hy) - b1, 0.0)
            d = min(d, np.hypot(dx, dy) if (dx > 0 or dy > 0) else -1.0)
        return float(d)

    def _occupy(self, cx, cy, hx, hy):
        self.occupied.append((cx - hx, cy - hy, cx + hx, cy + hy))

    def unique_name(self, base: str) -> str:
        n = sum(1 for it in self.items if it.name.startswith(base))
        return f"{base}{n}"

    # -- things on the table
    def add_clutter(self, kind: str, colour: str, at=None, margin=0.04) -> Item | None:
        rng, z = self.rng, self.table_z
        rgb = LIME if colour == "lime green" else COLOURS[colour]
        if kind == "mug":
            r, h = float(rng.uniform(0.035, 0.045)), float(rng.uniform(0.08, 0.11)); half = (r + 0.025, r)
        elif kind == "bottle":
            r, h = float(rng.uniform(0.03, 0.04)), float(rng.uniform(0.18, 0.26)); half = (r, r)
        elif kind == "can":
            r, h = 0.033, 0.12; half = (r, r)
        elif kind == "box":
            half = (float(rng.uniform(0.04, 0.08)), float(rng.uniform(0.04, 0.08))); h = float(rng.uniform(0.05, 0.15))
        elif kind == "book":
            half = (float(rng.uniform(0.08, 0.11)), float(rng.uniform(0.06, 0.08))); h = float(rng.uniform(0.02, 0.04))
        elif kind == "laptop":
            half = (0.165, 0.115); h = 0.02
        else:
            raise ValueError(kind)
        if at is None:
            at = self.find_spot(*half, margin=margin)
            if at is None:
                return None
        cx, cy = at
        name = self.unique_name(kind)
        specular = kind in ("can", "bottle") and colour in ("grey", "white") and rng.random() < 0.6
        tags = {"specular": True} if specular else {}
        if kind == "mug":
            self.parts += mug(name, (cx - 0.012, cy), z, r, h, rgb, **tags)
        elif kind == "bottle":
            self.parts += bottle(name, (cx, cy), z, r, h, rgb, **tags)
        elif kind == "can":
            self.parts.append(textured_cylinder(name, (cx, cy), z, r, h, rgb, **tags))
        else:
            self.parts.append(box(name, (cx - half[0], cy - half[1], z), (cx + half[0], cy + half[1], z + h), rgb, **tags))
        self._occupy(cx, cy, *half)
        noun = {"box": "box", "book": "book", "laptop": "laptop"}.get(kind, kind)
        it = Item(name, kind, colour, (cx, cy), half, z + h, f"the {colour} {noun}")
        self.items.append(it)
        if colour == "lime green":
            self.has_green = True
        return it

    def add_container(self, kind: str, colour: str, size_xy, at=None, height=None, margin=0.05) -> Item | None:
        rng, z = self.rng, self.table_z
        hx, hy = size_xy[0] / 2, size_xy[1] / 2
        if at is None:
            at = self.find_spot(hx, hy, margin=margin)
            if at is None:
                return None
        if height is None:
            height = float(rng.uniform(0.07, 0.1)) if kind == "bin" else float(rng.uniform(0.025, 0.04))
        wall = 0.012 if kind == "bin" else 0.01
        name = self.unique_name(kind)
        ps = open_bin(name, at, z, size_xy, height, wall, COLOURS[colour], role="container")
        self.parts += ps
        x0, y0, x1, y1, zf = ps[0].tags["interior"]
        self._occupy(at[0], at[1], hx, hy)
        it = Item(name, kind, colour, tuple(at), (hx, hy), z + height, f"the {colour} {kind}",
                  surface={"rect": [x0, y0, x1, y1], "z": zf, "walled": True}, extra={"area": size_xy[0] * size_xy[1]})
        self.items.append(it)
        return it

    def add_mat(self, texture_kind: str, size_xy, at=None, margin=0.04) -> Item | None:
        hx, hy = size_xy[0] / 2, size_xy[1] / 2
        if at is None:
            at = self.find_spot(hx, hy, margin=margin)
            if at is None:
                return None
        tex, word = make_named_texture(texture_kind, self.rng, origin=at)
        th = float(self.rng.uniform(0.005, 0.02))
        name = self.unique_name("mat")
        rect = (at[0] - hx, at[1] - hy, at[0] + hx, at[1] + hy)
        self.parts.append(mat(name, rect, self.table_z, th, (0.7, 0.7, 0.7), tex, role="mat"))
        self._occupy(at[0], at[1], hx, hy)
        it = Item(name, "mat", word, tuple(at), (hx, hy), self.table_z + th, word,
                  surface={"rect": list(rect), "z": self.table_z + th, "walled": False}, extra={"texture": texture_kind})
        self.items.append(it)
        return it

    def add_box_top(self, colour: str) -> Item | None:
        rng = self.rng
        hx, hy = float(rng.uniform(0.12, 0.16)), float(rng.uniform(0.1, 0.14))
        h = float(rng.uniform(0.12, 0.22))
        at = self.find_spot(hx, hy, margin=0.05)
        if at is None:
            return None
        name = self.unique_name("crate")
        rgb = (0.62, 0.47, 0.3) if colour == "cardboard" else COLOURS[colour]
        z = self.table_z
        self.parts.append(box(name, (at[0] - hx, at[1] - hy, z), (at[0] + hx, at[1] + hy, z + h), rgb, role="surface"))
        self._occupy(at[0], at[1], hx, hy)
        rect = [at[0] - hx, at[1] - hy, at[0] + hx, at[1] + hy]
        it = Item(name, "crate", colour, tuple(at), (hx, hy), z + h, f"the {colour} box",
                  surface={"rect": rect, "z": z + h, "walled": False})
        self.items.append(it)
        return it

    def add_shelf(self, colour: str, as_target=False) -> Item:
        """A shelf unit on the floor beside the table (long side), top reachable from above."""
        rng = self.rng
        sx, sy = float(rng.uniform(0.5, 0.8)), float(rng.uniform(0.3, 0.4))
        h = float(rng.uniform(0.85, 1.15))
        side = 1 if rng.random() < 0.5 else -1
        x = float(rng.uniform(-0.3, 0.3))
        y = side * (self.table_rect[3] + sy / 2 + float(rng.uniform(0.15, 0.35)))
        name = self.unique_name("shelf")
        self.parts += shelf(name, (x, y), (sx, sy), h, int(rng.integers(2, 4)), COLOURS[colour], role="shelf")
        rect = [x - sx / 2, y - sy / 2, x + sx / 2, y + sy / 2]
        it = Item(name, "shelf", colour, (x, y), (sx / 2, sy / 2), h, f"the {colour} shelf",
                  surface={"rect": rect, "z": h, "walled": False})
        self.items.append(it)
        return it

    def random_clutter(self, n: int, kinds=("mug", "bottle", "can", "box", "book", "laptop"), green_prob=0.25,
                       exclude: set | None = None) -> list[Item]:
        out, used = [], set(exclude or ())
        for _ in range(n):
            for _ in range(10):
                kind = str(self.rng.choice(kinds))
                colour = str(self.rng.choice(list(COLOURS)))
                if (kind, colour) not in used:
                    break
            if not self.has_green and self.rng.random() < green_prob:
                colour = "lime green"
            it = self.add_clutter(kind, colour)
            if it is not None:
                out.append(it)
                used.add((kind, colour))
        return out


# ---------------------------------------------------------------------------------------------
# wording
_TEMPLATES = [
    "{Verb} the {obj} {prep}.", "Please {verb} the {obj} {prep}.", "Could you {verb} the {obj} {prep}?",
    "The {obj} goes {prep}.", "I'd like the {obj} {prep}.", "Take the {obj} and {verb} it {prep}.",
    "{Verb} the {obj} {prep}, please.", "Your task: {verb} the {obj} {prep}.", "Go ahead and {verb} the {obj} {prep}.",
    "Can you {verb} this {obj} {prep}?", "{verb} {obj} {prep}", "Let's have the {obj} {prep}.",
]
_VERBS = ["place", "put", "set", "leave", "move", "drop off", "set down", "deposit"]


def instruction_text(rng: np.random.Generator, obj: str, prep: str) -> str:
    t = str(rng.choice(_TEMPLATES))
    v = str(rng.choice(_VERBS))
    s = t.format(verb=v, Verb=v[0].upper() + v[1:], obj=obj, prep=prep)
    return s[0].upper() + s[1:]


# ---------------------------------------------------------------------------------------------
@dataclass
class Goal:
    p_gt: np.ndarray                   # object base point where it should rest (world)
    prep: str                          # "in the left blue tray"
    region: dict
    target: dict
    look_at: np.ndarray                # where the camera aims (roughly)
    must_see: list = field(default_factory=list)   # world points that must project in-image (context)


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


def build_direct(L: Layout, held, rng) -> Resolver | None:
    shape, size = held[1], held[2]
    hx, hy = half_extents_xy(shape, size)
    v = rng.random()
    if v < 0.55:
        L.random_clutter(int(rng.integers(2, 6)))
        if rng.random() < 0.5:
            L.add_container(str(rng.choice(["bin", "tray"])), str(rng.choice(TARGET_COLOURS)),
                            (float(rng.uniform(0.25, 0.35)), float(rng.uniform(0.2, 0.3))))
        if rng.random() < 0.3:
            L.add_shelf(str(rng.choice(TARGET_COLOURS)))
        # the free spot with the most clearance (among random candidates) - "the empty part of the table"
        best, best_c = None, -1.0
        x0, y0, x1, y1 = L.table_rect
        for _ in range(300):
            cx, cy = float(rng.uniform(x0 + hx + 0.05, x1 - hx - 0.05)), float(rng.uniform(y0 + hy + 0.05, y1 - hy - 0.05))
            c = L.clearance(cx, cy, hx, hy)
            if c > best_c:
                best, best_c = (cx, cy), c
        if best is None or best_c < 0.08:
            return None
        prep = str(rng.choice(["on the table", "onto the table", "on the tabletop", "on the empty part of the table",
                               "somewhere free on the table", "on the clear area of the table", "down on the table"]))
        p = np.array([best[0], best[1], L.table_z])
        region = _rect_region(L.table_rect, L.table_z, hx, hy, exclude=[list(map(lambda v: round(v, 4), r)) for r in L.occupied])
        g = Goal(p, prep, region, {"name": "table", "kind": "table", "desc": "the table", "clearance_m": round(best_c, 3)}, p)
        return lambda T: g
    if v < 0.8:
        colour = "cardboard" if rng.random() < 0.6 else str(rng.choice(TARGET_COLOURS))
        it = L.add_box_top(colour)
        if it is None:
            return None
        L.random_clutter(int(rng.integers(1, 5)))
        word = "cardboard box" if colour == "cardboard" else f"{colour} box"
        prep = str(rng.choice([f"on top of the {word}", f"onto the {word}", f"on the {word}'s lid", f"up on the {word}"]))
        g = _surface_goal(it, hx, hy, prep, rng)
        return lambda T: g
    colour = str(rng.choice(TARGET_COLOURS))
    it = L.add_shelf(colour, as_target=True)
    L.random_clutter(int(rng.integers(1, 5)))
    prep = str(rng.choice(["on top of the shelf", f"on top of the {colour} shelf", "onto the top of the shelf unit",
                           f"on the {colour} shelf's top"]))
    g = _surface_goal(it, hx, hy, prep, rng)
    return lambda T: g


def _cam_dirs(T: np.ndarray) -> dict[str, np.ndarray]:
    r = T[:3, 0][:2]
    d = T[:3, 1][:2]   # image-down: horizontal part points towards the viewer
    r = r / (np.linalg.norm(r) + 1e-9)
    d = d / (np.linalg.norm(d) + 1e-9)
    return {"right": r, "left": -r, "front": d, "behind": -d}


def build_relative(L: Layout, held, rng) -> Resolver | None:
    shape, size = held[1], held[2]
    hx, hy = half_extents_xy(shape, size)
    items = L.random_clutter(int(rng.integers(3, 6)), kinds=("mug", "bottle", "can", "box", "book"))
    if len(items) < 2:
        return None
    descs = [it.desc for it in items]
    refs = [it for it in items if descs.count(it.desc) == 1]
    if not refs:
        return None
    ref = refs[int(rng.integers(len(refs)))]
    between = rng.random() < 0.2 and len(refs) >= 2
    other = None
    if between:
        cands = [it for it in refs if it is not ref and 0.2 < np.hypot(it.center[0] - ref.center[0], it.center[1] - ref.center[1]) < 0.6]
        other = cands[0] if cands else None
    gap = float(rng.uniform(0.04, 0.07))
    if other is not None:
        c = (np.array(ref.center) + np.array(other.center)) / 2
        if L.clearance(c[0], c[1], hx, hy) < 0.03:
            return None
        p = np.array([c[0], c[1], L.table_z])
        prep = str(rng.choice([f"between {ref.desc} and {other.desc}", f"in between {ref.desc} and {other.desc}",
                               f"midway between {ref.desc} and {other.desc}"]))
        g = Goal(p, prep, {"type": "disk_xy", "cx": round(p[0], 4), "cy": round(p[1], 4), "r": 0.06, "z": round(L.table_z, 4)},
                 {"name": ref.name, "kind": ref.kind, "desc": ref.desc, "relation": "between", "other": other.desc},
                 p, must_see=[np.array([*ref.center, ref.top_z]), np.array([*other.center, other.top_z])])
        return lambda T: g
    relation = str(rng.choice(["left", "right", "front", "behind"]))

    def resolve(T: np.ndarray) -> Goal | None:
        rel = relation
        if rel in ("front", "behind") and T[2, 2] < -0.94:   # near top-down: front/behind is unclear
            rel = "left" if rel == "front" else "right"
        d = _cam_dirs(T)[rel]
        # extent of the reference's footprint and of the object's footprint along d
        ext_ref = abs(d[0]) * ref.half[0] + abs(d[1]) * ref.half[1]
        ext_obj = abs(d[0]) * hx + abs(d[1]) * hy
        c = np.array(ref.center) + d * (ext_ref + ext_obj + gap)
        if L.clearance(c[0], c[1], hx, hy) < 0.03 - 1e-9 and not _clear_except(L, c, hx, hy, ref):
            return None
        if not L.free(c[0], c[1], hx, hy, 0.0) and not _clear_except(L, c, hx, hy, ref):
            return None
        words = {"left": ["to the left of", "on the left side of", "left of", "just left of"],
                 "right": ["to the right of", "on the right side of", "right of", "just right of"],
                 "front": ["in front of", "in front of", "just in front of"],
                 "behind": ["behind", "just behind", "at the back of"]}[rel]
        prep = f"{rng.choice(words)} {ref.desc}"
        p = np.array([c[0], c[1], L.table_z])
        return Goal(p, prep, {"type": "disk_xy", "cx": round(p[0], 4), "cy": round(p[1], 4), "r": 0.06, "z": round(L.table_z, 4)},
                    {"name": ref.name, "kind": ref.kind, "desc": ref.desc, "relation": rel, "gap_m": round(gap, 3)},
                    p, must_see=[np.array([*ref.center, ref.top_z])])
    return resolve


def _clear_except(L: Layout, c, hx, hy, ref: Item) -> bool:
    """Free of every occupied rect but the reference's own (we sit next to it with `gap`)."""
    x0, y0, x1, y1 = L.table_rect
    if c[0] - hx < x0 + 0.03 or c[0] + hx > x1 - 0.03 or c[1] - hy < y0 + 0.03 or c[1] + hy > y1 - 0.03:
        return False
    rr = (ref.center[0] - ref.half[0], ref.center[1] - ref.half[1], ref.center[0] + ref.half[0], ref.center[1] + ref.half[1])
    m = 0.03
    for r in L.occupied:
        if np.allclose(r, rr):
            continue
        a0, b0, a1, b1 = r
        if c[0] + hx + m > a0 and c[0] - hx - m < a1 and c[1] + hy + m > b0 and c[1] - hy - m < b1:
            return False
    return True


def build_semantic(L: Layout, held, rng) -> Resolver | None:
    shape, size = held[1], held[2]
    hx, hy = half_extents_xy(shape, size)
    kind = str(rng.choice(["tray", "bin"]))
    colour = str(rng.choice(TARGET_COLOURS))
    mode = str(rng.choice(["leftright", "leftright", "size", "nearest", "middle"]))
    n_same = 3 if mode == "middle" else 2
    sizes = []
    for i in range(n_same):
        if mode == "size":
            s = (0.36, 0.28) if i == 0 else (0.24, 0.2)
        else:
            s = (float(rng.uniform(0.24, 0.32)), float(rng.uniform(0.2, 0.26)))
        sizes.append(s)
    same = []
    for s in sizes:
        it = L.add_container(kind, colour, s, margin=0.05)
        if it is None:
            return None
        same.append(it)
    # a distractor container of another colour, and clutter
    other_col = str(rng.choice([c for c in TARGET_COLOURS if c != colour]))
    L.add_container(kind, other_col, (float(rng.uniform(0.24, 0.3)), float(rng.uniform(0.2, 0.25))))
    ref = None
    if mode == "nearest":
        ref = L.add_clutter(str(rng.choice(["mug", "bottle", "laptop", "book"])), str(rng.choice(["black", "white", "pink", "purple"])))
        if ref is None:
            return None
    L.random_clutter(int(rng.integers(0, 3)), exclude={(ref.kind, ref.colour)} if ref else None)
    noun = f"{colour} {kind}"
    if mode == "size":
        tgt = same[0] if rng.random() < 0.5 else same[1]
        word = "larger" if tgt is same[0] else "smaller"
        prep = str(rng.choice([f"in the {word} {noun}", f"into the {word} of the two {noun}s",
                               f"in the {'big' if word == 'larger' else 'small'} {noun}"]))

        def res_size(T):
            return _container_goal(tgt, hx, hy, prep, same, mode)
        return res_size
    if mode == "nearest":
        dists = [np.hypot(it.center[0] - ref.center[0], it.center[1] - ref.center[1]) for it in same]
        i = int(np.argmin(dists))
        if sorted(dists)[1] - dists[i] < 0.15:
            return None
        tgt = same[i]
        prep = str(rng.choice([f"in the {noun} closest to {ref.desc}", f"into the {noun} next to {ref.desc}",
                               f"in the {noun} nearest {ref.desc}"]))
        return lambda T: _container_goal(tgt, hx, hy, prep, same, mode, extra_see=[np.array([*ref.center, ref.top_z])])
    pick = int(rng.integers(2))

    def res_lr(T):
        # order the candidates by image column from this camera
        us = []
        for it in same:
            uv, z = project_world(np.array([[*it.center, it.surface["z"]]]), _INTR_CACHE["intr"], T)
            us.append(float(uv[0, 0]))
        vs = []
        for it in same:
            uv, z = project_world(np.array([[*it.center, it.surface["z"]]]), _INTR_CACHE["intr"], T)
            vs.append(float(uv[0, 1]))
        order = np.argsort(us)
        if min(np.diff(np.sort(us))) < 60:
            return None
        # "left"/"middle" must read clearly: the candidates spread mostly along the image rows
        if np.ptp(vs) > 0.6 * np.ptp(us):
            return None
        if mode == "middle":
            tgt = same[order[1]]
            prep = str(rng.choice([f"in the middle {noun}", f"into the {noun} in the middle", f"in the centre {noun}"]))
        else:
            side = ["left", "right"][pick]
            tgt = same[order[0]] if side == "left" else same[order[-1]]
            prep = str(rng.choice([f"in the {side} {noun}", f"into the {noun} on the {side}", f"in the {side}-hand {noun}"]))
        return _container_goal(tgt, hx, hy, prep, same, mode)
    return res_lr


_INTR_CACHE: dict[str, Any] = {}


def _container_goal(it: Item, hx, hy, prep, same, mode, extra_see=()) -> Goal:
    g = _surface_goal(it, hx, hy, prep, None)
    g.target.update({"disambiguation": mode, "n_candidates": len(same)})
    g.must_see = [np.array([*s.center, s.surface["z"]]) for s in same] + list(extra_see)
    g.look_at = np.mean([np.array([*s.center, s.surface["z"]]) for s in same], axis=0)
    return g


def build_texture(L: Layout, held, rng) -> Resolver | None:
    shape, size = held[1], held[2]
    hx, hy = half_extents_xy(shape, size)
    n = int(rng.integers(2, 5))
    kinds = list(rng.choice(TEXTURE_KINDS, n, replace=False))
    mats = []
    for k in kinds:
        it = L.add_mat(str(k), (float(rng.uniform(0.22, 0.34)), float(rng.uniform(0.2, 0.3))), margin=0.04)
        if it is not None:
            mats.append(it)
    if len(mats) < 2:
        return None
    L.random_clutter(int(rng.integers(0, 3)))
    tgt = mats[int(rng.integers(len(mats)))]
    w = tgt.desc
    nouns = {"checkered": ["checkered mat", "checkerboard", "chequered board"], "striped": ["striped mat", "striped placemat", "mat with stripes"],
             "polka-dot": ["polka-dot mat", "mat with polka dots", "dotted placemat"], "plaid": ["plaid placemat", "tartan mat", "plaid cloth"],
             "wooden": ["wooden board", "wood-grain cutting board", "wooden mat"], "marble": ["marble slab", "marble board", "marble tile"]}[w]
    noun = str(rng.choice(nouns))
    prep = str(rng.choice([f"on the {noun}", f"onto the {noun}", f"on top of the {noun}"]))
    g = _surface_goal(tgt, hx, hy, prep, rng)
    g.target.update({"texture": tgt.extra["texture"], "n_candidates": len(mats)})
    g.must_see = [np.array([*m.center, m.surface["z"]]) for m in mats]
    g.look_at = np.mean(g.must_see, axis=0)
    return g and (lambda T: g)


BUILDERS = {"direct_surface": build_direct, "relative_positioning": build_relative,
            "semantic_disambiguation": build_semantic, "variable_texture": build_texture}


# ---------------------------------------------------------------------------------------------
# checks
def _cast(scene: o3d.t.geometry.RaycastingScene, origins: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    rays = np.concatenate([origins, dirs], axis=1).astype(np.float32)
    return scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()


def footprint_probe(p: np.ndarray, shape: str, size, scale: float) -> np.ndarray:
    hx, hy = half_extents_xy(shape, size)
    offs = [(0, 0)] + [(sx * hx * scale, sy * hy * scale) for sx in (-1, 1) for sy in (-1, 1)]
    return np.array([[p[0] + a, p[1] + b, p[2]] for a, b in offs])


def check_goal(renderer: SceneRenderer, p: np.ndarray, shape: str, size, eye: np.ndarray,
               clearance_m: float) -> str | None:
    """None if P_GT is usable from this camera, else the reason."""
    sc = renderer.scene
    height = size[2] if shape == "box" else size[1]
    # 1. collision-free with clearance: object volume samples lifted 4 mm
    hx, hy = half_extents_xy(shape, size)
    xs = np.linspace(-hx - clearance_m, hx + clearance_m, 6)
    ys = np.linspace(-hy - clearance_m, hy + clearance_m, 6)
    zs = np.linspace(0.006, height, 4)
    g = np.array([[p[0] + a, p[1] + b, p[2] + c] for a in xs for b in ys for c in zs], np.float32)
    dist = sc.compute_distance(o3d.core.Tensor(g)).numpy()
    if dist.min() < 0.004:
        return "collision"
    # 2. reachable from above: nothing over the footprint (+1 cm)
    top = footprint_probe(p + [0, 0, 0.005], shape, (hx * 2 + 0.02, hy * 2 + 0.02, height) if shape == "box" else (hx + 0.01, height), 1.0)
    up = np.tile([0.0, 0.0, 1.0], (len(top), 1))
    if np.isfinite(_cast(sc, top, up)).any():
        return "covered"
    # 3. visible: the surface at P_GT and around it is what the camera sees
    probes = footprint_probe(p + [0, 0, 0.002], shape, size, 0.6)
    d = probes - eye
    dn = np.linalg.norm(d, axis=1)
    t = _cast(sc, np.tile(eye, (len(probes), 1)), d / dn[:, None])
    vis = t >= dn - 0.008
    if not vis[0] or vis.sum() < 4:
        return "occluded"
    return None


def sample_camera(rng: np.random.Generator, aim: np.ndarray, cfg: GenConfig) -> tuple[np.ndarray, dict]:
    r = float(rng.uniform(*cfg.distance_m))
    top = rng.random() < cfg.topdown_frac
    el = np.deg2rad(rng.uniform(*(cfg.topdown_elev_deg if top else cfg.oblique_elev_deg)))
    az = float(rng.uniform(0, 2 * np.pi))
    jitter = np.array([*rng.normal(0, 0.06, 2), 0.0])
    target = aim + jitter
    eye = target + r * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    T = look_at(eye, target)
    return T, {"distance_m": round(r, 3), "elevation_deg": round(float(np.rad2deg(el)), 1),
               "azimuth_deg": round(float(np.rad2deg(az)), 1), "view": "top_down" if top else "oblique"}


def _in_image(uv: np.ndarray, z: np.ndarray, cfg: GenConfig, border: int) -> bool:
    return bool(np.all(z > 0.1) and np.all(uv[:, 0] >= border) and np.all(uv[:, 0] <= cfg.width - 1 - border)
                and np.all(uv[:, 1] >= border) and np.all(uv[:, 1] <= cfg.height - 1 - border))


def _view_dirs(intr: CameraIntrinsics, T: np.ndarray) -> np.ndarray:
    uu, vv = np.meshgrid(np.arange(intr.width), np.arange(intr.height))
    d = np.stack([(uu - intr.cx) / intr.fx, (vv - intr.cy) / intr.fy, np.ones_like(uu, float)], -1)
    return d @ T[:3, :3].T


def noisy_frame(renderer: SceneRenderer, intr: CameraIntrinsics, T: np.ndarray, noise: StereoNoiseModel,
                rng: np.random.Generator, name: str):
    r = renderer.render(intr, T)
    spec_ids = [i for i, p in enumerate(renderer.parts) if p.tags.get("specular")]
    spec = np.isin(r.part_id, spec_ids) if spec_ids else None
    depth = noise.apply(r.depth_m, rng, focal_px=intr.fx, color=r.color, specular_mask=spec, normal_world=r.normal_world,
                        view_dir_world=_view_dirs(intr, T) if spec is not None else None, light_dir=renderer.light_dir)
    return RGBDFrame(r.color, depth, intr, T, name=name), r


def held_object_view(held, rng: np.random.Generator, cfg: GenConfig, intr: CameraIntrinsics) -> ObjectObservation:
    name, shape, size, rgb = held
    at = (20.0, 20.0)
    top_z = 0.3
    if shape == "box":
        ob = [box("object", (at[0] - size[0] / 2, at[1] - size[1] / 2, top_z), (at[0] + size[0] / 2, at[1] + size[1] / 2, top_z + size[2]), rgb, role="object")]
        h = size[2]
    else:
        ob = [textured_cylinder("object", at, top_z, size[0], size[1], rgb, role="object")]
        h = size[1]
    parts = pedestal_scene(ob, at, top_z)
    ren = SceneRenderer(parts)
    for _ in range(20):
        r = float(rng.uniform(0.4, 0.6))
        el = np.deg2rad(rng.uniform(35, 65))
        az = float(rng.uniform(0, 2 * np.pi))
        c = np.array([at[0], at[1], top_z + h / 2])
        T = look_at(c + r * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)]), c)
        frame, rr = noisy_frame(ren, intr, T, cfg.noise, rng, "object")
        mask = rr.part_id == len(parts) - 1
        if mask.sum() > 200 and np.count_nonzero(frame.depth_m[mask] > 0) > 100:
            return ObjectObservation(frame, mask)
    raise RuntimeError("could not render a usable object view")


def generate_task(index: int, seed: int, category: str, cfg: GenConfig | None = None) -> PlacementTask:
    cfg = cfg or GenConfig()
    rng = np.random.default_rng([seed, index])
    intr = cfg.intrinsics()
    _INTR_CACHE["intr"] = intr
    held = HELD_OBJECTS[int(rng.integers(len(HELD_OBJECTS)))]
    name, shape, size, _ = held
    reasons: dict[str, int] = {}
    for attempt in range(cfg.layout_tries):
        L = Layout(rng)
        resolver = BUILDERS[category](L, held, rng)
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
            why = check_goal(renderer, goal.p_gt, shape, size, T[:3, 3], cfg.clearance_m)
            if why is not None:
                reasons[why] = reasons.get(why, 0) + 1
                continue
            scene, _ = noisy_frame(renderer, intr, T, cfg.noise, rng, "scene")
            u, v = float(uv[0, 0]), float(uv[0, 1])
            d = scene.depth_m[int(round(v)), int(round(u))]
            obj = held_object_view(held, rng, cfg, intr)
            gt = {"p_world": [round(float(x), 5) for x in goal.p_gt], "pixel": [round(u, 2), round(v, 2)],
                  "region": goal.region, "target": goal.target, "object_name": name, "object_shape": shape,
                  "object_size_m": list(size), "footprint_radius_m": round(footprint_radius(shape, size), 4),
                  "camera": cam_info, "has_green_object": L.has_green,
                  "depth_at_pixel_m": round(float(d), 4), "generator": {"version": GENERATOR_VERSION, "seed": seed,
                                                                         "index": index, "attempts": attempt + 1}}
            return PlacementTask(instruction=instruction_text(rng, name, goal.prep), scene=scene, object=obj,
                                 category=category, ground_truth=gt, task_id=f"{index:03d}-{category}")
    raise RuntimeError(f"task {index} ({category}): no valid layout/camera after {cfg.layout_tries} layouts: {reasons}")


def _category_of(index: int, n: int) -> str:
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
             "categories": {c: sum(1 for r in rows if r["category"] == c) for c in CATEGORIES},
             "config": _cfg_dict(cfg), "tasks": [{k: r[k] for k in ("task_id", "category", "instruction")} for r in rows],
             "build_s": round(time.perf_counter() - t0, 2)}
    (out / "index.json").write_text(json.dumps(index, indent=1))
    return index


def _cfg_dict(cfg: GenConfig) -> dict:
    d = asdict(cfg)
    d["noise"] = cfg.noise.to_dict()
    return d


def _maybe_tqdm(it, on: bool, total: int, desc: str):
    if not on:
        return it
    from tqdm import tqdm
    return tqdm(it, total=total, desc=desc, unit="task")
