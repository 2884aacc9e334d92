"""The `orientation` category (issue #23): an elongated object goes into a narrow corridor - a
narrow tray, a slot between two rails, or the gap between two obstacles - turned away from the
object's held yaw, so it fits only when the placement turns it.

The held object is carried with its long axis along world x (the held view renders it so); the
corridor's axis is 40-90 deg away from that either way. The ground-truth region is the corridor's
centre with the object's allowed long-axis directions: every direction (1 deg steps, modulo 180,
the box is symmetric) at which the true object at P_GT keeps `ALLOWED_CLEARANCE_M` from the true
meshes - measured, not assumed.
"""
from __future__ import annotations

import numpy as np
import open3d as o3d

from ...geometry import CameraIntrinsics
from ..render import SceneRenderer, box, open_bin
from .goals import Goal, Resolver
from .layout import COLOURS, TARGET_COLOURS, Layout

ORIENTATION = "orientation"
# elongated held objects (name, shape, size sx > sy so the long axis is world x while held, albedo)
ORIENT_OBJECTS = [
    ("battery pack", "box", (0.18, 0.05, 0.04), (0.2, 0.3, 0.8)),
    ("tool case", "box", (0.22, 0.06, 0.05), (0.8, 0.2, 0.15)),
    ("pencil case", "box", (0.20, 0.045, 0.035), (0.9, 0.6, 0.1)),
    ("ruler block", "box", (0.17, 0.04, 0.03), (0.6, 0.8, 0.3)),
]
GOAL_CLEARANCE_M = 0.015       # the generator's usability check around the turned footprint
ALLOWED_CLEARANCE_M = 0.003    # an allowed yaw keeps this far from every true surface
VARIANTS = ("tray", "slot", "between")


def _rot(deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _place(parts, axis_deg: float, centre_xy) -> None:
    """Turn parts built about the origin by axis_deg and move them to centre_xy (in place)."""
    R = _rot(axis_deg)
    for p in parts:
        p.mesh.rotate(R, center=(0.0, 0.0, 0.0))
        p.mesh.translate((centre_xy[0], centre_xy[1], 0.0))


def box_samples(p_base, size, axis_deg: float, step_m: float = 0.008) -> np.ndarray:
    """Points filling a box object resting at p_base with its long (x) axis at axis_deg, step_m
    apart (closer than a 1 cm wall plus twice the allowed clearance: no wall slips between them)."""
    sx, sy, sz = size
    xs = np.linspace(-sx / 2, sx / 2, int(np.ceil(sx / step_m)) + 1)
    ys = np.linspace(-sy / 2, sy / 2, int(np.ceil(sy / step_m)) + 1)
    zs = np.linspace(0.006, sz, 4)
    g = np.array([[a, b, c] for a in xs for b in ys for c in zs])
    return g @ _rot(axis_deg).T + np.asarray(p_base, float)


def allowed_axes(scene: o3d.t.geometry.RaycastingScene, p_base, size) -> list[list[float]]:
    """Intervals [lo, hi] (deg, lo in [0, 180), hi may pass 180) of the object's long-axis
    directions at which it keeps ALLOWED_CLEARANCE_M from the scene at p_base."""
    angs = np.arange(180)
    pts = np.concatenate([box_samples(p_base, size, a) for a in angs]).astype(np.float32)
    d = scene.compute_distance(o3d.core.Tensor(pts)).numpy().reshape(len(angs), -1).min(axis=1)
    ok = d >= ALLOWED_CLEARANCE_M
    if ok.all():
        return [[0.0, 180.0]]
    start = int(np.argmin(ok))          # a blocked direction: intervals start after it
    out, i = [], 0
    while i < 180:
        a = (start + i) % 180
        if ok[a]:
            j = i
            while j + 1 < 180 and ok[(start + j + 1) % 180]:
                j += 1
            lo = float(a)
            out.append([lo, lo + (j - i)])
            i = j + 1
        else:
            i += 1
    return out


def build_orientation(L: Layout, held, rng, intr: CameraIntrinsics) -> Resolver | None:
    _, shape, size, _ = held
    length, width, _ = size
    variant = VARIANTS[int(rng.integers(len(VARIANTS)))]
    axis = float(rng.uniform(40.0, 90.0)) * (1 if rng.random() < 0.5 else -1)
    gap = width + float(rng.uniform(0.04, 0.055))
    run = length + float(rng.uniform(0.05, 0.09))
    side_w = 0.01 if variant == "tray" else (0.03 if variant == "slot" else float(rng.uniform(0.06, 0.09)))
    rx, ry = run / 2 + (0.01 if variant == "tray" else 0.0), gap / 2 + side_w
    corners = np.array([[sx * rx, sy * ry, 0.0] for sx in (-1, 1) for sy in (-1, 1)]) @ _rot(axis).T
    hx, hy = (float(v) for v in np.abs(corners[:, :2]).max(axis=0))
    at = L.find_spot(hx, hy, margin=0.06)
    if at is None:
        return None
    colour = str(rng.choice(TARGET_COLOURS))
    z = L.table_z
    if variant == "tray":
        name = L.unique_name("tray")
        parts = open_bin(name, (0.0, 0.0), z, (run + 0.02, gap + 0.02), float(rng.uniform(0.03, 0.05)), 0.01,
                         COLOURS[colour], role="container")
        z_goal, prep = z + 0.01, str(rng.choice([f"in the narrow {colour} tray", f"into the long {colour} tray",
                                                 f"in the {colour} tray"]))
    else:
        h = float(rng.uniform(0.025, 0.04)) if variant == "slot" else float(rng.uniform(0.05, 0.09))
        other = str(rng.choice([c for c in TARGET_COLOURS if c != colour]))
        name = L.unique_name("rail" if variant == "slot" else "block")
        cols = (colour, colour) if variant == "slot" else (colour, other)
        parts = [box(f"{name}.{k}", (-run / 2, sgn * gap / 2 - (side_w if sgn < 0 else 0.0), z),
                     (run / 2, sgn * gap / 2 + (side_w if sgn > 0 else 0.0), z + h), COLOURS[c])
                 for k, (sgn, c) in enumerate(zip((-1, 1), cols))]
        z_goal = z
        prep = (str(rng.choice([f"in the slot between the two {colour} rails", f"into the gap between the {colour} rails",
                                f"in the {colour} slot"])) if variant == "slot" else
                str(rng.choice([f"between the {colour} block and the {other} block",
                                f"in the gap between the {colour} and {other} blocks"])))
    _place(parts, axis, at)
    L.parts += parts
    L._occupy(at[0], at[1], hx, hy)
    L.random_clutter(int(rng.integers(1, 4)))
    p = np.array([at[0], at[1], z_goal])
    ends = [np.array([at[0], at[1], z_goal]) + _rot(axis) @ np.array([s * run / 2, 0.0, 0.0]) for s in (-1, 1)]
    target = {"name": name, "kind": variant, "desc": prep, "axis_deg": round(axis % 180.0, 2),
              "gap_m": round(gap, 4), "run_m": round(run, 4)}
    region = {"type": "disk_xy", "cx": round(float(p[0]), 4), "cy": round(float(p[1]), 4), "r": 0.03,
              "z": round(float(z_goal), 4), "axis_deg": round(axis % 180.0, 2), "object_axis_held_deg": 0.0,
              "note": "the object's base centre within r, its long axis in one of allowed_axis_deg (mod 180)"}
    allowed = allowed_axes(SceneRenderer(L.parts).scene, p, size)
    if not axis_allowed(axis, allowed) or axis_allowed(0.0, allowed):
        return None   # the corridor must take the object turned, and only turned
    region["allowed_axis_deg"] = allowed
    g = Goal(p, prep, region, target, p.copy(), must_see=ends, yaw_deg=axis)
    return lambda T: g


def axis_allowed(axis_deg: float, allowed: list[list[float]]) -> bool:
    return axis_error_deg(axis_deg, allowed) == 0.0


def axis_error_deg(axis_deg: float, allowed: list[list[float]]) -> float:
    """How far (deg) a long-axis direction is from the allowed ones (0 inside), modulo 180."""
    a = float(axis_deg) % 180.0
    best = 180.0
    for lo, hi in allowed:
        for x in (a, a + 180.0):
            if lo <= x <= hi:
                return 0.0
            best = min(best, abs((x - lo + 90.0) % 180.0 - 90.0), abs((x - hi + 90.0) % 180.0 - 90.0))
    return best
