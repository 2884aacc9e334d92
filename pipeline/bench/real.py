"""The real-depth benchmark: labelled targets on real RGB-D frames (issue #21).

The frames live outside the repository (../shared/data/rgbd-real: YCB-Video tables and TUM desks,
Kinect-class depth); `real_targets.json` beside this module labels them: per frame the table region
the world pose is fitted to, per target a pixel, a category and how its ground-truth surface point
is derived from the depth. The synthetic benchmark's depth is clean; these frames are what a real
sensor returns (noise growing with range, holes on dark and shiny surfaces, flying pixels at edges).

World pose: a frame has no pose of its own, so T_world_cam puts the table plane (RANSAC over the
labelled region) at z = 0 with z up. Ground truth: the target pixel's ray meets a plane fitted
(least squares, outliers beyond 1 cm dropped) to the readings within `radius_m` of the target on
the target's surface (those within 2 cm of the table plane's height there, or for a container's
floor, within 2 cm of the target's own reading). The held object is the generator's sample battery
(5 x 8 x 3.5 cm) or, where a target says so, a smaller block, seen by its own rendered view.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..geometry import CameraIntrinsics, RGBDFrame, back_project, depth_to_points_cam, look_at
from ..task import ObjectObservation, PlacementTask, read_color, read_depth
from .metrics import PS_THRESHOLD_CM

TARGETS_FILE = Path(__file__).with_name("real_targets.json")
CATEGORIES = ("open_table", "textured", "next_to_object", "container", "table_edge", "occluded")
# open surface: the footprint fits on free, seen table around the marker, so P* must stay at P_init
OPEN_CATEGORIES = ("open_table", "textured")


@dataclass(frozen=True)
class RealFrame:
    name: str
    frame: RGBDFrame          # with T_world_cam (table at z = 0, z up)
    sensor: str
    table_normal_cam: np.ndarray
    table_offset_m: float     # plane n . p + d = 0 in the camera frame, n towards the camera


def load_targets(path: str | Path = TARGETS_FILE) -> dict[str, Any]:
    doc = json.loads(Path(path).read_text())
    for t in doc["targets"]:
        if t["category"] not in CATEGORIES:
            raise InputError("real_targets.category", f"target {t['id']}: {t['category']!r} is not one of {CATEGORIES}")
        if t["frame"] not in doc["frames"]:
            raise InputError("real_targets.frame", f"target {t['id']}: unknown frame {t['frame']!r}")
    return doc


def _fit_plane(p: np.ndarray, iters: int = 300, thresh_m: float = 0.01, seed: int = 0) -> tuple[np.ndarray, float]:
    """RANSAC plane (n, d) with n . p + d = 0, refined by least squares on its inliers."""
    rng = np.random.default_rng(seed)
    best, best_n = None, -1
    for _ in range(iters):
        a, b, c = p[rng.choice(len(p), 3, replace=False)]
        n = np.cross(b - a, c - a)
        if np.linalg.norm(n) < 1e-9:
            continue
        n /= np.linalg.norm(n)
        k = int((np.abs(p @ n - n @ a) < thresh_m).sum())
        if k > best_n:
            best, best_n = (n, -float(n @ a)), k
    n, d = best
    inl = p[np.abs(p @ n + d) < thresh_m]
    c = inl.mean(axis=0)
    n = np.linalg.svd(inl - c, full_matrices=False)[2][-1]
    return n, -float(n @ c)


def table_pose(frame: RGBDFrame, roi_px) -> tuple[np.ndarray, np.ndarray, float]:
    """T_world_cam with the table plane (fitted to the readings in roi_px = [u0, v0, u1, v1]) at
    z = 0, z up (towards the camera), x along the camera's x; and the plane in the camera frame."""
    u0, v0, u1, v1 = (int(x) for x in roi_px)
    mask = np.zeros(frame.depth_m.shape, bool)
    mask[v0:v1, u0:u1] = True
    p, _ = depth_to_points_cam(frame.depth_m, frame.intrinsics, mask & (frame.depth_m > 0), stride=2)
    if len(p) < 100:
        raise InputError("real_targets.table_roi", f"only {len(p)} depth readings in the table region {roi_px}")
    n, d = _fit_plane(p)
    if d < 0:                      # the normal points towards the camera (the camera is above the table)
        n, d = -n, -d
    z = n
    x = np.array([1.0, 0, 0]) - n[0] * n
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R_world_cam = np.stack([x, y, z])          # rows: world axes in the camera frame
    T = np.eye(4)
    T[:3, :3] = R_world_cam
    T[:3, 3] = -R_world_cam @ (-d * n)         # the plane point nearest the camera is the world origin
    return T, n, d


def load_real_frame(root: str | Path, name: str, spec: dict) -> RealFrame:
    root = Path(root)
    meta = json.loads((root / spec["folder"] / "intrinsics.json").read_text())
    intr = CameraIntrinsics(meta["fx"], meta["fy"], meta["cx"], meta["cy"], meta["width"], meta["height"])
    c = read_color(root / spec["folder"] / "color" / spec["color"], f"{name}.color")
    d = read_depth(root / spec["folder"] / "depth" / spec["depth"], meta["depth_scale"], f"{name}.depth")
    T, n, off = table_pose(RGBDFrame(c, d, intr), spec["table_roi"])
    return RealFrame(name, RGBDFrame(c, d, intr, T, name=name), spec.get("sensor", "kinect"), n, off)


def surface_point_cam(rf: RealFrame, pixel, radius_m: float, floor: bool = False) -> tuple[np.ndarray, dict]:
    """Ground truth: the pixel's ray through a plane fitted to the surface readings around it.

    The readings: within radius_m (in the camera frame) of the first guess, and on the target's
    surface - within 2 cm of the table plane's height there, or (floor=True, a container) of the
    target's own median reading. Returns the camera-frame point and the fit's figures."""
    f = rf.frame
    u, v = float(pixel[0]), float(pixel[1])
    ray = back_project(u, v, 1.0, f.intrinsics)[0]
    n, d = rf.table_normal_cam, rf.table_offset_m
    r_px = int(np.ceil(radius_m * f.intrinsics.fx / max(0.3, float(-d / (n @ ray)))))
    h, w = f.depth_m.shape
    y0, y1, x0, x1 = max(0, int(v) - r_px), min(h, int(v) + r_px + 1), max(0, int(u) - r_px), min(w, int(u) + r_px + 1)
    vv, uu = np.mgrid[y0:y1, x0:x1]
    dd = f.depth_m[y0:y1, x0:x1]
    ok = np.isfinite(dd) & (dd > 0)
    p = back_project(uu[ok], vv[ok], dd[ok], f.intrinsics)
    if floor:
        centre = ray * float(np.median(dd[ok][np.hypot(uu[ok] - u, vv[ok] - v) <= max(3, r_px / 3)]))
    else:
        centre = ray * float(-d / (n @ ray))
    near = np.linalg.norm(p - centre, axis=1) <= radius_m
    height = p @ n + d
    same = np.abs(height - (centre @ n + d)) <= 0.02
    q = p[near & same]
    if len(q) < 20:
        raise InputError("real_targets.pixel", f"{rf.name} pixel ({u:.0f}, {v:.0f}): only {len(q)} surface readings "
                                               f"within {radius_m * 100:.0f} cm - not a measurable surface")
    for _ in range(3):
        c = q.mean(axis=0)
        nn = np.linalg.svd(q - c, full_matrices=False)[2][-1]
        res = (q - c) @ nn
        keep = np.abs(res) <= max(0.01, 3 * 1.4826 * np.median(np.abs(res)))
        if keep.all():
            break
        q = q[keep]
    t = float(nn @ c / (nn @ ray))
    # the pixel itself must see that surface (not a chair seat or the floor past the table's edge)
    at = np.hypot(uu[ok] - u, vv[ok] - v) <= 2.5
    if not at.any() or abs(float(np.median(dd[ok][at])) - t * ray[2]) > max(0.015, 0.01 * t):
        raise InputError("real_targets.pixel", f"{rf.name} pixel ({u:.0f}, {v:.0f}) does not see the surface its "
                                               "ground truth is fitted to (its own reading is off that plane)")
    tilt = float(np.degrees(np.arccos(min(1.0, abs(nn @ n)))))
    return ray * t, {"n_readings": int(len(q)), "residual_mm": round(float(np.std(res)) * 1e3, 2),
                     "tilt_deg": round(tilt, 1), "coverage": round(float(ok.mean()), 3)}


def object_observation(size_m=(0.05, 0.08, 0.035)) -> ObjectObservation:
    """The held object's own pre-grasp view, rendered as the generator's sample does."""
    from .render import SceneRenderer
    from .sample import object_parts
    w, h = 640, 480
    f = 0.9 * w
    intr = CameraIntrinsics(fx=f, fy=f, cx=(w - 1) / 2, cy=(h - 1) / 2, width=w, height=h)
    oparts = object_parts(size=tuple(size_m))
    T = look_at(eye=(-1.5 - 0.25, 0.05, 0.75), target=(-1.5, 0.0, 0.31))
    r = SceneRenderer(oparts).render(intr, T)
    return ObjectObservation(RGBDFrame(r.color, r.depth_m, intr, T, name="object"), r.part_id == len(oparts) - 1)


def make_task(rf: RealFrame, target: dict, obj: ObjectObservation) -> PlacementTask:
    """A PlacementTask whose ground truth projects onto the target pixel (for the edit simulator)."""
    gt = target.get("gt", {})
    p_cam, fit = surface_point_cam(rf, target["pixel"], gt.get("radius_m", 0.04), gt.get("kind") == "floor")
    T = rf.frame.T_world_cam
    p_world = T[:3, :3] @ p_cam + T[:3, 3]
    return PlacementTask(instruction=target.get("instruction", "place the object at the marker"), scene=rf.frame,
                         object=obj, category=target["category"], task_id=target["id"],
                         ground_truth={"p_world": [float(x) for x in p_world], "fit": fit})


# the edits the benchmark places from: the edit simulator's artefacts that keep the dot visible
EDITS = ("clean", "resample_gemini", "colour_shift", "jpeg", "crop_square", "pad_square", "reframe_3_2")
METHODS = ("pixel",) + EDITS        # pixel: the target pixel itself, no edit and no marker detection
WITHIN_CM = 1.0


def _scene_config(sensor: str):
    """The placement config for a frame: its sensor's scene model."""
    from dataclasses import replace
    from ..place import PlaceConfig
    cfg = PlaceConfig()
    return replace(cfg, scene=replace(cfg.scene, sensor=sensor))


def run_real_benchmark(root: str | Path, methods=METHODS, targets_path: str | Path = TARGETS_FILE, seed: int = 0,
                       limit: int | None = None, place_config=None, progress: bool = False) -> list[dict[str, Any]]:
    """One row per (target, method): status, P_init, P*, PE to the ground truth, shift P* - P_init."""
    import sys
    import time
    from ..objects import object_geometry
    from ..place import place
    from ..scene_model import build_scene_model
    from .editsim import simulate
    doc = load_targets(targets_path)
    targets = doc["targets"][:limit] if limit else doc["targets"]
    frames: dict[str, tuple] = {}
    objects: dict[tuple, tuple] = {}
    rows = []
    for i, t in enumerate(targets):
        if t["frame"] not in frames:
            rf = load_real_frame(root, t["frame"], doc["frames"][t["frame"]])
            cfg = place_config if place_config is not None else _scene_config(rf.sensor)
            frames[t["frame"]] = (rf, cfg, build_scene_model(rf.frame, cfg.scene))
        rf, cfg, hm = frames[t["frame"]]
        size = tuple(t.get("object_size_m", (0.05, 0.08, 0.035)))
        if size not in objects:
            obs = object_observation(size)
            objects[size] = (obs, object_geometry(obs, cfg.object))
        obs, og = objects[size]
        task = make_task(rf, t, obs)
        p_gt = task.p_gt_world
        for m in methods:
            t0 = time.perf_counter()
            if m == "pixel":
                res = place(rf.frame, None, pixel=tuple(t["pixel"]), config=cfg, scene_model=hm, object_geom=og)
            else:
                edited, _ = simulate(task, m, seed=seed, dot_at="gt")
                res = place(rf.frame, None, edited=edited, config=cfg, scene_model=hm, object_geom=og)
            row = {"id": t["id"], "frame": t["frame"], "category": t["category"], "method": m,
                   "status": res.status.value, "message": res.message, "wall_ms": round((time.perf_counter() - t0) * 1e3, 1),
                   "p_gt_world": [round(float(x), 5) for x in p_gt],
                   "p_init_world": None if res.p_init_world is None else [round(float(x), 5) for x in res.p_init_world],
                   "p_star_world": None if res.p_star_world is None else [round(float(x), 5) for x in res.p_star_world],
                   "pe_cm": None, "shift_cm": None}
            if res.p_star_world is not None:
                row["pe_cm"] = round(float(np.linalg.norm(res.p_star_world - p_gt)) * 100, 3)
                row["shift_cm"] = round(float(np.linalg.norm(res.p_star_world - res.p_init_world)) * 100, 3)
            rows.append(row)
        if progress:
            print(f"\r{i + 1}/{len(targets)} targets", end="", file=sys.stderr, flush=True)
    if progress:
        print(file=sys.stderr)
    return rows


def summarize_real(rows: list[dict[str, Any]], ps_threshold_cm: float = PS_THRESHOLD_CM) -> dict[str, Any]:
    """Per method and category: n, PS, the flyable PS, mean PE, statuses; per method the share of
    open-surface targets whose P* lies within 1 cm of P_init.

    PS is the synthetic benchmark's and the paper's (metrics.summarize): % of all targets with a P*
    within 5 cm of the truth - the placement point. A P* the default vehicle then refuses to fly
    (`plan_failed`: its 25 cm rotor disk would meet a monitor beside the release point) is a right
    placement this vehicle cannot reach, so it is counted apart: `ps_flyable` = % of all targets that
    end `ok` with PE <= 5 cm. Mean PE is over the targets with a P*."""
    out: dict[str, Any] = {}
    for m in dict.fromkeys(r["method"] for r in rows):
        mr = [r for r in rows if r["method"] == m]
        cats = {}
        for c in [c for c in CATEGORIES if any(r["category"] == c for r in mr)] + ["all"]:
            cr = mr if c == "all" else [r for r in mr if r["category"] == c]
            placed = [r for r in cr if r["pe_cm"] is not None]
            right = [r for r in placed if r["pe_cm"] <= ps_threshold_cm]
            shifts = [r["shift_cm"] for r in cr if r["shift_cm"] is not None]
            statuses: dict[str, int] = {}
            for r in cr:
                statuses[r["status"]] = statuses.get(r["status"], 0) + 1
            cats[c] = {"n": len(cr), "n_placed": len(placed),
                       "ps": round(100.0 * len(right) / len(cr), 1),
                       "ps_flyable": round(100.0 * sum(r["status"] == "ok" for r in right) / len(cr), 1),
                       "pe_mean_cm": round(float(np.mean([r["pe_cm"] for r in placed])), 2) if placed else None,
                       "shift_mean_cm": round(float(np.mean(shifts)), 2) if shifts else None,
                       "statuses": dict(sorted(statuses.items()))}
        op = [r for r in mr if r["category"] in OPEN_CATEGORIES]
        within = sum(1 for r in op if r["shift_cm"] is not None and r["shift_cm"] <= WITHIN_CM)
        out[m] = {"categories": cats, "open_n": len(op),
                  "open_plan_failed": sum(1 for r in op if r["status"] == "plan_failed"),
                  "open_within_1cm_pct": round(100.0 * within / len(op), 1) if op else None}
    return out


def real_markdown(summary: dict[str, Any]) -> str:
    cats = [c for c in CATEGORIES if any(c in s["categories"] for s in summary.values())] + ["all"]
    lines = ["| method | " + " | ".join(cats) + " | open within 1 cm |", "|---|" + "---:|" * (len(cats) + 1)]
    for m, s in summary.items():
        cells = []
        for c in cats:
            x = s["categories"].get(c)
            cells.append("" if x is None else f"{x['ps']:.0f} % ({x['ps_flyable']:.0f} %) / "
                                              f"{x['pe_mean_cm'] if x['pe_mean_cm'] is not None else '-'} cm")
        lines.append(f"| {m} | " + " | ".join(cells) + f" | {s['open_within_1cm_pct']:.0f} % |")
    first = next(iter(summary.values()))
    n = {c: first["categories"][c]["n"] for c in cats}
    lines.append("")
    lines.append("Cells: PS@5cm (P* within 5 cm of the truth, as the synthetic benchmark scores it) (in brackets: of "
                 "those, the plans the default vehicle flies - status ok) / mean PE over the targets with a P*. Open "
                 f"within 1 cm: P* within 1 cm of P_init over the {first['open_n']} open_table + textured targets "
                 f"({first['open_plan_failed']} of them then plan_failed on the vehicle body's clearance). "
                 "Targets per category: " + ", ".join(f"{c} {n[c]}" for c in cats) + ". Statuses (all targets, first method): "
                 + ", ".join(f"{k} {v}" for k, v in first["categories"]["all"]["statuses"].items()) + ".")
    return "\n".join(lines)
