"""One builder per benchmark category: each fills a Layout and returns a Resolver (camera -> Goal),
or None when the sampled layout cannot host the category's goal (the caller re-samples)."""
from __future__ import annotations

import numpy as np

from ...geometry import CameraIntrinsics, project_world
from ..shapes import half_extents_xy
from ..textures import TEXTURE_KINDS
from .goals import Goal, Resolver, _container_goal, _rect_region, _surface_goal
from .layout import TARGET_COLOURS, Item, Layout
from .orientation import ORIENTATION, build_orientation

def build_direct(L: Layout, held, rng, intr: CameraIntrinsics) -> Resolver | None:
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


def build_relative(L: Layout, held, rng, intr: CameraIntrinsics) -> Resolver | None:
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


def build_semantic(L: Layout, held, rng, intr: CameraIntrinsics) -> Resolver | None:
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
            uv, z = project_world(np.array([[*it.center, it.surface["z"]]]), intr, T)
            us.append(float(uv[0, 0]))
        vs = []
        for it in same:
            uv, z = project_world(np.array([[*it.center, it.surface["z"]]]), intr, T)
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



def build_texture(L: Layout, held, rng, intr: CameraIntrinsics) -> Resolver | None:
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


# category -> builder(layout, held object, rng, scene intrinsics) -> Resolver | None
BUILDERS = {"direct_surface": build_direct, "relative_positioning": build_relative,
            "semantic_disambiguation": build_semantic, "variable_texture": build_texture,
            ORIENTATION: build_orientation}
