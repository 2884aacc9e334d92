"""The tabletop scene a task is built on: the room and table, and the things placed on it (clutter,
containers, mats, box tops, shelves), with the occupancy the category builders sample free spots from."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..render import Part, box, open_bin
from ..shapes import bottle, mat, mug, shelf, table, textured_cylinder
from ..textures import checker_local, make_named_texture, speckle, wood

COLOURS: dict[str, tuple[float, float, float]] = {
    "red": (0.8, 0.12, 0.1), "blue": (0.15, 0.3, 0.8), "yellow": (0.92, 0.8, 0.15),
    "orange": (0.95, 0.5, 0.1), "purple": (0.5, 0.25, 0.65), "white": (0.9, 0.9, 0.88),
    "grey": (0.5, 0.5, 0.52), "green": (0.15, 0.5, 0.2), "pink": (0.95, 0.55, 0.7), "black": (0.06, 0.06, 0.07),
}
TARGET_COLOURS = ("red", "blue", "yellow", "orange", "purple", "green", "grey", "white")
LIME = (0.35, 0.95, 0.2)   # a green thing already in the scene (tests the marker detector)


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
