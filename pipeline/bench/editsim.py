"""Edit simulator: a test instrument for the marker detector (never reported as a model).

For each task it writes what an image-editing model might return: a neon-green dot plus one
labelled artifact of the kinds real editors are documented to produce
(shared/docs/editor-apis.md sections 0 and 7): resampling to provider-native sizes/aspects,
a few-pixel shift/zoom, JPEG/WebP compression, global colour/lighting change, a faint or tiny
dot, two dots, a hallucinated extra object, a distorted region, a green object already in the
scene, and no dot at all. Each image's label says which status the detector should report.

Where the dot goes: by default at the simulated User-Click pixel of the same task (the `click`
localizer's noise, same sigma and seed), so a detected dot's placement error compares per task
with the click run: any difference is what the edit artifacts and the detector add. `dot_at="gt"`
puts it at the GT pixel instead (then the comparison is with the `gt` run).

Layout: <out>/<artifact>/<task_id>.png (edited image, possibly at another size) and
<out>/labels.json. Each artifact folder is a replay folder (`bench run --localizer replay`).
"""
from __future__ import annotations

import json
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import multiprocessing as mp
import cv2
import numpy as np

from ..task import PlacementTask, load_task
from .localizers import SimClickLocalizer, gt_pixel, task_rng

NEON = (57, 255, 20)

# artifact -> (group, expected status). Groups: visible (the dot stays visible: expect ok),
# failure (expect the named failure), faint (ok or faint_marker both acceptable; reported apart).
ARTIFACTS: dict[str, tuple[str, str]] = {
    "clean": ("visible", "ok"),
    "resample_gemini": ("visible", "ok"),
    "resample_qwen": ("visible", "ok"),
    "resample_kontext": ("visible", "ok"),
    "shift_zoom": ("visible", "ok"),
    "jpeg": ("visible", "ok"),
    "webp": ("visible", "ok"),
    "colour_shift": ("visible", "ok"),
    "tiny_dot": ("visible", "ok"),
    "green_in_scene": ("visible", "ok"),
    "combo_gemini": ("visible", "ok"),
    "combo_qwen": ("visible", "ok"),
    "faint_dot": ("faint", "faint_marker"),
    "no_dot": ("failure", "no_marker"),
    "two_dots": ("failure", "ambiguous_marker"),
    "hallucinated_object": ("failure", "object_hallucinated"),
    "distorted_region": ("failure", "scene_distorted"),
    # re-framings (the editor answered with another framing), each with JPEG or WebP and a colour shift
    "crop_square": ("visible", "ok"),
    "pad_square": ("visible", "ok"),
    "reframe_3_2": ("visible", "ok"),
    "zoom_in": ("visible", "ok"),
    "rotate": ("visible", "ok"),
    "dot_in_margin": ("failure", "marker_out_of_view"),
    "reframed_no_dot": ("failure", "no_marker"),
    "reframed_two_dots": ("failure", "ambiguous_marker"),
    "reframed_hallucinated": ("failure", "object_hallucinated"),
    "reframed_distorted": ("failure", "scene_distorted"),
}

REFRAMINGS = ("crop_square", "pad_square", "reframe_3_2", "zoom_in", "rotate")

# provider-native output sizes by aspect (editor-apis.md section 1, 5)
NATIVE_SIZES = {
    "gemini": {16 / 9: (1376, 768), 4 / 3: (1200, 896), 1.0: (1024, 1024)},
    "qwen": {16 / 9: (1360, 768), 4 / 3: (1184, 896), 1.0: (1024, 1024)},
    "kontext": {16 / 9: (1392, 752), 4 / 3: (1184, 880), 1.0: (1024, 1024)},
}


def _native(provider: str, w: int, h: int) -> tuple[int, int]:
    sizes = NATIVE_SIZES[provider]
    a = min(sizes, key=lambda k: abs(np.log(k) - np.log(w / h)))
    return sizes[a]


def draw_dot(img: np.ndarray, uv, radius: float, colour=NEON, alpha: float = 1.0) -> np.ndarray:
    """Anti-aliased filled disk at a sub-pixel position, alpha-blended."""
    sh = 4
    layer = np.zeros(img.shape[:2], np.uint8)
    c = (int(round(uv[0] * (1 << sh))), int(round(uv[1] * (1 << sh))))
    cv2.circle(layer, c, int(round(radius * (1 << sh))), 255, -1, cv2.LINE_AA, sh)
    a = (layer.astype(np.float32) / 255.0 * alpha)[..., None]
    out = img.astype(np.float32) * (1 - a) + np.asarray(colour, np.float32) * a
    return np.clip(np.round(out), 0, 255).astype(np.uint8)


def _codec(img: np.ndarray, ext: str, quality: int) -> np.ndarray:
    flag = cv2.IMWRITE_JPEG_QUALITY if ext == ".jpg" else cv2.IMWRITE_WEBP_QUALITY
    ok, buf = cv2.imencode(ext, cv2.cvtColor(img, cv2.COLOR_RGB2BGR), [flag, quality])
    assert ok
    return cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def _shift_zoom(img: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, dict]:
    h, w = img.shape[:2]
    s = float(rng.uniform(1.01, 1.03)) * (1 if rng.random() < 0.5 else -1)
    s = abs(s) if s > 0 else 1 / abs(s)
    tx, ty = (float(x) for x in rng.uniform(-4, 4, 2))
    M = np.array([[s, 0, (1 - s) * w / 2 + tx], [0, s, (1 - s) * h / 2 + ty]])
    return cv2.warpAffine(img, M, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE), \
        {"zoom": round(s, 4), "shift_px": [round(tx, 2), round(ty, 2)]}


def _colour(img: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, dict]:
    gain = rng.uniform(0.9, 1.1, 3)
    off = rng.uniform(-12, 12, 3)
    gamma = float(rng.uniform(0.85, 1.15))
    x = (img.astype(np.float32) / 255.0) ** gamma * 255.0 * gain + off
    return np.clip(x, 0, 255).astype(np.uint8), {"gain": np.round(gain, 3).tolist(), "offset": np.round(off, 1).tolist(),
                                                 "gamma": round(gamma, 3)}


def _far_pixel(task: PlacementTask, uv, rng, min_dist: float) -> tuple[float, float]:
    """Another pixel on a surface (valid depth, facing up-ish), at least min_dist px from uv."""
    h, w = task.scene.height, task.scene.width
    d = task.scene.depth_m
    for _ in range(400):
        u, v = float(rng.uniform(40, w - 40)), float(rng.uniform(40, h - 40))
        if np.hypot(u - uv[0], v - uv[1]) >= min_dist and d[int(v), int(u)] > 0:
            return u, v
    return (uv[0] + min_dist if uv[0] + min_dist < w - 20 else uv[0] - min_dist), uv[1]


def _hallucinate(img: np.ndarray, uv, rng) -> tuple[np.ndarray, dict]:
    """Paste a shaded object of a colour the scene does not have near the dot."""
    h, w = img.shape[:2]
    out = img.copy()
    bw, bh = int(w * rng.uniform(0.06, 0.09)), int(h * rng.uniform(0.08, 0.12))
    ang = float(rng.uniform(0, 2 * np.pi))
    dist = 0.12 * w
    cx = int(np.clip(uv[0] + dist * np.cos(ang), bw, w - bw))
    cy = int(np.clip(uv[1] + dist * np.sin(ang), bh, h - bh))
    col = np.array([(230, 40, 200), (30, 200, 230), (250, 140, 0), (120, 60, 20)][int(rng.integers(4))], np.float32)
    yy, xx = np.mgrid[0:2 * bh, 0:2 * bw]
    ell = ((xx - bw) / bw) ** 2 + ((yy - bh) / bh) ** 2 <= 1.0
    shade = (0.6 + 0.4 * (1 - yy / (2 * bh)))[..., None]
    y0, x0 = cy - bh, cx - bw
    patch = out[y0:y0 + 2 * bh, x0:x0 + 2 * bw].astype(np.float32)
    patch[ell] = (col * shade)[ell]
    out[y0:y0 + 2 * bh, x0:x0 + 2 * bw] = np.clip(patch, 0, 255).astype(np.uint8)
    return out, {"bbox": [x0, y0, 2 * bw, 2 * bh], "colour": col.astype(int).tolist()}


def _distort(img: np.ndarray, uv, rng) -> tuple[np.ndarray, dict]:
    """Warp a textured region (away from the dot) with a smooth displacement field."""
    h, w = img.shape[:2]
    g = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY).astype(np.float32)
    energy = cv2.blur(np.abs(cv2.Laplacian(g, cv2.CV_32F)), (61, 61))
    rw, rh = int(w * 0.22), int(h * 0.3)
    yy, xx = np.mgrid[0:h, 0:w]
    far = np.hypot(xx - uv[0], yy - uv[1]) > 0.08 * w + max(rw, rh) / 2
    inside = (xx > rw // 2) & (xx < w - rw // 2) & (yy > rh // 2) & (yy < h - rh // 2)
    e = np.where(far & inside, energy, -1)
    cy, cx = np.unravel_index(int(np.argmax(e)), e.shape)
    x0, y0 = cx - rw // 2, cy - rh // 2
    ry, rx = np.mgrid[0:rh, 0:rw].astype(np.float32)
    amp = float(rng.uniform(6, 10)) * w / 640
    win = np.sin(np.pi * rx / rw) * np.sin(np.pi * ry / rh)
    mx = rx + x0 + amp * win * np.sin(2 * np.pi * ry / (rh / 2.0))
    my = ry + y0 + amp * win * np.cos(2 * np.pi * rx / (rw / 2.0))
    out = img.copy()
    out[y0:y0 + rh, x0:x0 + rw] = cv2.remap(img, mx.astype(np.float32), my.astype(np.float32), cv2.INTER_LINEAR,
                                            borderMode=cv2.BORDER_REFLECT)
    return out, {"bbox": [int(x0), int(y0), rw, rh], "amplitude_px": round(amp, 1)}


def _window(extent: int, size: int, keep: list[float], margin: float, centre: float | None = None) -> int:
    """Start of a window of `size` in [0, extent) as close to centred as possible that keeps every
    coordinate of `keep` at least `margin` inside (editors' crops are not always centred)."""
    x0 = (extent - size) / 2 if centre is None else centre - size / 2
    lo = max(k for k in keep) + margin - size   # the window must start at or after this...
    hi = min(k for k in keep) - margin          # ...and at or before this
    if lo <= hi:
        x0 = min(max(x0, lo), hi)
    return int(round(min(max(x0, 0), extent - size)))


def _affine_out(img: np.ndarray, M: np.ndarray, size: tuple[int, int], border=cv2.BORDER_REFLECT_101,
                value=(0, 0, 0)) -> np.ndarray:
    """img seen through M (2x3, input px -> output px) at `size`; area-filtered when shrinking."""
    scale = float(np.sqrt(abs(np.linalg.det(M[:, :2]))))
    src = img
    if scale < 0.999:  # shrink with an area filter first (as a resizer does), so the warp does not alias
        k = scale
        src = cv2.resize(img, (max(1, int(round(img.shape[1] * k))), max(1, int(round(img.shape[0] * k)))),
                         interpolation=cv2.INTER_AREA)
        S = np.array([[img.shape[1] / src.shape[1], 0, 0], [0, img.shape[0] / src.shape[0], 0], [0, 0, 1]])
        M = (np.vstack([M, [0, 0, 1]]) @ S)[:2]
    return cv2.warpAffine(src, M, size, flags=cv2.INTER_CUBIC, borderMode=border, borderValue=value)


def reframe(img: np.ndarray, kind: str, rng: np.random.Generator, keep: list[tuple[float, float]]
            ) -> tuple[np.ndarray, dict]:
    """One re-framing an editor may answer with. Returns the image and {kind, M (input px -> output
    px), size}; crops keep the points of `keep` (the dot(s), an added object) in view."""
    h, w = img.shape[:2]
    ku, kv = [p[0] for p in keep], [p[1] for p in keep]
    info: dict[str, Any] = {"kind": kind}
    border, value = cv2.BORDER_REFLECT_101, (0, 0, 0)
    if kind == "crop_square":        # an editor asked for 1:1, or one that only answers in 1024x1024
        side = min(w, h)
        x0, y0 = _window(w, side, ku, 0.06 * side), _window(h, side, kv, 0.06 * side)
        s = 1024 / side
        M, size = np.array([[s, 0, -x0 * s], [0, s, -y0 * s]]), (1024, 1024)
    elif kind == "pad_square":       # letterboxed to a square
        side = max(w, h)
        s = 1024 / side
        M, size = np.array([[s, 0, (side - w) / 2 * s], [0, s, (side - h) / 2 * s]]), (1024, 1024)
        border = cv2.BORDER_CONSTANT
        value = (0, 0, 0) if rng.random() < 0.5 else (255, 255, 255)
        info["pad"] = list(value)
    elif kind == "reframe_3_2":      # a 4:3 or 16:9 input re-framed to 3:2 (1248x832)
        if w / h > 1.5:
            cw, ch = int(round(1.5 * h)), h
        else:
            cw, ch = w, int(round(w / 1.5))
        x0, y0 = _window(w, cw, ku, 0.05 * cw), _window(h, ch, kv, 0.05 * ch)
        s = 1248 / cw
        M, size = np.array([[s, 0, -x0 * s], [0, s, -y0 * s]]), (1248, 832)
    elif kind == "zoom_in":          # zoomed by 6-10 %
        z = float(rng.uniform(1.06, 1.10))
        cw, ch = w / z, h / z
        x0 = _window(w, int(cw), ku, 0.04 * w, w / 2 + float(rng.uniform(-0.02, 0.02)) * w)
        y0 = _window(h, int(ch), kv, 0.04 * h, h / 2 + float(rng.uniform(-0.02, 0.02)) * h)
        M, size = np.array([[z, 0, -x0 * z], [0, z, -y0 * z]]), (w, h)
        info["zoom"] = round(z, 4)
    elif kind == "rotate":           # slightly rotated (2-3 degrees)
        ang = float(rng.uniform(2.0, 3.0)) * (1 if rng.random() < 0.5 else -1)
        M, size = cv2.getRotationMatrix2D((w / 2, h / 2), ang, 1.0), (w, h)
        info["angle_deg"] = round(ang, 3)
    else:
        raise ValueError(f"unknown re-framing {kind!r}")
    info["M"] = np.round(M, 6).tolist()
    info["size"] = list(size)
    return _affine_out(img, M, size, border, value), info


def _fits(kind: str, w: int, h: int, keep: list[tuple[float, float]]) -> bool:
    """Whether a cropping re-framing can keep all of `keep` in view."""
    if kind == "crop_square":
        side = min(w, h)
        return all(np.ptp([p[i] for p in keep]) < side * 0.85 for i in (0, 1))
    if kind == "reframe_3_2":
        cw, ch = (1.5 * h, h) if w / h > 1.5 else (w, w / 1.5)
        return np.ptp([p[0] for p in keep]) < 0.85 * cw and np.ptp([p[1] for p in keep]) < 0.85 * ch
    return True


def _reframed(img: np.ndarray, kind: str, rng, keep) -> tuple[np.ndarray, dict]:
    """A re-framing with the colour shift and codec a provider adds on the way."""
    img, colour = _colour(img, rng)
    out, info = reframe(img, kind, rng, keep)
    ext, q = (".jpg", int(rng.integers(70, 90))) if rng.random() < 0.5 else (".webp", int(rng.integers(65, 85)))
    info.update(colour=colour, codec=ext[1:], quality=q)
    return _codec(out, ext, q), info


DOT_AT = ("click", "gt")


def dot_pixel(task: PlacementTask, dot_at: str = "click", click_sigma_px: float = 3.0, seed: int = 0) -> tuple[float, float]:
    """Where the simulated editor puts the dot: the GT pixel, or the same task's simulated click."""
    if dot_at == "gt":
        return gt_pixel(task)
    if dot_at == "click":
        return SimClickLocalizer(task, click_sigma_px, seed).localize_sync().pixel
    raise ValueError(f"dot_at must be one of {DOT_AT}, got {dot_at!r}")


def simulate(task: PlacementTask, artifact: str, seed: int = 0, dot_at: str = "click",
             click_sigma_px: float = 3.0) -> tuple[np.ndarray, dict[str, Any]]:
    """(edited image, label) for one task and artifact."""
    if artifact not in ARTIFACTS:
        raise ValueError(f"unknown artifact {artifact!r}")
    rng = task_rng(seed, f"{task.task_id}/{artifact}")
    img = task.scene.color
    h, w = img.shape[:2]
    uv = dot_pixel(task, dot_at, click_sigma_px, seed)
    r = 0.0055 * w
    info: dict[str, Any] = {}
    group, expected = ARTIFACTS[artifact]
    if artifact in ("no_dot", "reframed_no_dot", "dot_in_margin"):
        out = img.copy()
    elif artifact == "tiny_dot":
        out = draw_dot(img, uv, max(2.2, 0.0022 * w))
    elif artifact == "faint_dot":
        # a washed-out mark: low-saturation green, half transparent
        out = draw_dot(img, uv, r, colour=(120, 200, 110), alpha=0.55)
    else:
        out = draw_dot(img, uv, r)
    if artifact == "two_dots":
        uv2 = _far_pixel(task, uv, rng, 0.15 * w)
        out = draw_dot(out, uv2, r)
        info["second_dot"] = [round(uv2[0], 1), round(uv2[1], 1)]
    elif artifact == "hallucinated_object":
        out, info["object"] = _hallucinate(out, uv, rng)
    elif artifact == "distorted_region":
        out, info["region"] = _distort(out, uv, rng)
    elif artifact == "colour_shift":
        out, info["colour"] = _colour(out, rng)
    elif artifact == "shift_zoom":
        out, info["warp"] = _shift_zoom(out, rng)
    elif artifact == "jpeg":
        q = int(rng.integers(70, 90))
        out, info["quality"] = _codec(out, ".jpg", q), q
    elif artifact == "webp":
        q = int(rng.integers(65, 85))
        out, info["quality"] = _codec(out, ".webp", q), q
    elif artifact.startswith("resample_"):
        size = _native(artifact.split("_", 1)[1], w, h)
        out = cv2.resize(out, size, interpolation=cv2.INTER_CUBIC)
        info["size"] = list(size)
    elif artifact == "combo_gemini":
        out, info["warp"] = _shift_zoom(out, rng)
        out, info["colour"] = _colour(out, rng)
        size = _native("gemini", w, h)
        out = cv2.resize(out, size, interpolation=cv2.INTER_CUBIC)
        info["size"] = list(size)
    elif artifact in REFRAMINGS:
        out, info["reframe"] = _reframed(out, artifact, rng, [uv])
    elif artifact == "dot_in_margin":
        # letterboxed, and the model drew its marker in the padding: no input pixel is under it
        out, info["reframe"] = _reframed(img, "pad_square", rng, [uv])
        M = np.array(info["reframe"]["M"])
        top = float(M[1, 2])                     # height of the top bar (output px)
        left = float(M[0, 2])
        e_uv = (512.0, top / 2) if top >= left else (left / 2, 512.0)
        out = draw_dot(out, e_uv, r * 1024 / max(w, h))   # the usual dot, at the output's scale
        info["dot_edit_px"] = [round(e_uv[0], 1), round(e_uv[1], 1)]
    elif artifact.startswith("reframed_"):
        keep = [uv]
        if artifact == "reframed_two_dots":
            uv2 = _far_pixel(task, uv, rng, 0.15 * w)
            out = draw_dot(out, uv2, r)
            info["second_dot"] = [round(uv2[0], 1), round(uv2[1], 1)]
            keep.append(uv2)
        elif artifact == "reframed_hallucinated":
            out, info["object"] = _hallucinate(out, uv, rng)
            x, y, bw, bh = info["object"]["bbox"]
            keep += [(x, y), (x + bw, y + bh)]
        elif artifact == "reframed_distorted":
            out, info["region"] = _distort(out, uv, rng)
            x, y, bw, bh = info["region"]["bbox"]
            keep += [(x + bw / 4, y + bh / 4), (x + 3 * bw / 4, y + 3 * bh / 4)]
        kinds = [k for k in REFRAMINGS if _fits(k, w, h, keep)]
        kind = kinds[int(rng.integers(len(kinds)))]
        out, info["reframe"] = _reframed(out, kind, rng, keep)
    elif artifact == "combo_qwen":
        out, info["warp"] = _shift_zoom(out, rng)
        size = _native("qwen", w, h)
        out = _codec(cv2.resize(out, size, interpolation=cv2.INTER_CUBIC), ".webp", 80)
        info["size"], info["quality"] = list(size), 80
    label = {"task_id": task.task_id, "category": task.category, "artifact": artifact, "group": group,
             "expected_status": expected, "dot_at": dot_at,
             "dot_pixel": None if artifact in ("no_dot", "reframed_no_dot", "dot_in_margin") else [round(uv[0], 2), round(uv[1], 2)],
             "out_size": [int(out.shape[1]), int(out.shape[0])], **info}
    return out, label


def applicable(task: PlacementTask, artifact: str) -> bool:
    if artifact == "green_in_scene":
        return bool((task.ground_truth or {}).get("has_green_object"))
    return True


def _write_one(args) -> list[dict]:
    task_dir, out, artifacts, seed, dot_at, sigma = args
    task = load_task(task_dir)
    labels = []
    for a in artifacts:
        if not applicable(task, a):
            continue
        img, lab = simulate(task, a, seed, dot_at, sigma)
        d = Path(out) / a
        d.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(d / f"{task.task_id}.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        labels.append(lab)
    return labels


def _pool(workers):
    workers = workers if workers is not None else min(2, os.cpu_count() or 1)
    return ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) if workers > 1 else None


def write_edits(tasks_dir, out_dir, artifacts=None, seed: int = 0, limit: int | None = None,
                workers: int | None = None, dot_at: str = "click", click_sigma_px: float = 3.0) -> list[dict]:
    from .runner import list_tasks
    if dot_at not in DOT_AT:
        raise ValueError(f"dot_at must be one of {DOT_AT}, got {dot_at!r}")
    arts = list(artifacts or ARTIFACTS)
    dirs = list_tasks(tasks_dir)[: limit or None]
    jobs = [(str(d), str(out_dir), arts, seed, dot_at, float(click_sigma_px)) for d in dirs]
    pool = _pool(workers)
    try:
        res = list(pool.map(_write_one, jobs)) if pool else [_write_one(j) for j in jobs]
    finally:
        if pool:
            pool.shutdown()
    labels = [lab for r in res for lab in r]
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    (Path(out_dir) / "labels.json").write_text(json.dumps({"seed": seed, "dot_at": dot_at, "click_sigma_px": click_sigma_px, "artifacts": {a: list(ARTIFACTS[a]) for a in arts},
                                                           "labels": labels}, indent=1))
    return labels


def _eval_one(args) -> list[dict]:
    """Detector + placement for one task's edited images (same path as the replay backend)."""
    task_dir, edits_dir, labels = args
    from ..localize.marker import detect_marker
    from ..localize.base import LocalizationResult
    from ..errors import Status
    from .runner import score, _place
    task = load_task(task_dir)
    rows = []
    for lab in labels:
        p = Path(edits_dir) / lab["artifact"] / f"{task.task_id}.png"
        edited = cv2.cvtColor(cv2.imread(str(p), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
        t0 = time.perf_counter()
        det = detect_marker(task.scene.color, edited)
        loc = LocalizationResult(det.pixel, det.status, "editsim", message=det.message,
                                 timings_ms={"total": (time.perf_counter() - t0) * 1e3})
        row = score(task, loc, _place(task, loc), f"editsim:{lab['artifact']}")
        row.update({"artifact": lab["artifact"], "group": lab["group"], "expected_status": lab["expected_status"],
                    "detected_status": str(det.status),
                    "det_pixel_err_px": None if det.pixel is None or lab["dot_pixel"] is None else
                    round(float(np.hypot(det.pixel[0] - lab["dot_pixel"][0], det.pixel[1] - lab["dot_pixel"][1])), 3)})
        rows.append(row)
    return rows


def evaluate_editsim(tasks_dir, edits_dir, click_report=None, workers: int | None = None) -> dict[str, Any]:
    """Run the detector on every simulated edit; per-artifact MPS, PE, classification; writes
    <edits_dir>/editsim_report.{json,md} and returns {"per_artifact", "acceptance", "markdown"}."""
    from .runner import list_tasks
    edits = Path(edits_dir)
    labels = json.loads((edits / "labels.json").read_text())["labels"]
    by_task: dict[str, list] = {}
    for lab in labels:
        by_task.setdefault(lab["task_id"], []).append(lab)
    dirs = {d.name: d for d in list_tasks(tasks_dir)}
    jobs = [(str(dirs[t]), str(edits), labs) for t, labs in by_task.items() if t in dirs]
    t0 = time.perf_counter()
    pool = _pool(workers)
    try:
        res = list(pool.map(_eval_one, jobs)) if pool else [_eval_one(j) for j in jobs]
    finally:
        if pool:
            pool.shutdown()
    rows = [r for rr in res for r in rr]
    click = {}
    if click_report:
        for line in open(Path(click_report) / "results.jsonl"):
            r = json.loads(line)
            if r.get("localizer") == "click":
                click[r["task_id"]] = r
    out = summarize_editsim(rows, click)
    out["wall_s"] = round(time.perf_counter() - t0, 2)
    (edits / "editsim_results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    md = editsim_markdown(out)
    out["markdown"] = md
    (edits / "editsim_report.json").write_text(json.dumps({k: v for k, v in out.items() if k != "markdown"}, indent=1))
    (edits / "editsim_report.md").write_text(md)
    return out


def summarize_editsim(rows: list[dict], click: dict[str, dict] | None = None) -> dict[str, Any]:
    click = click or {}
    per: dict[str, dict] = {}
    for a in ARTIFACTS:
        rs = [r for r in rows if r["artifact"] == a]
        if not rs:
            continue
        n = len(rs)
        ok = [r for r in rs if r["detected_status"] == "ok"]
        pes = [r["pe_cm"] for r in rs if r["pe_cm"] is not None and r["detected_status"] == "ok"]
        paired = [(r["pe_cm"], click[r["task_id"]]["pe_cm"]) for r in rs
                  if r["task_id"] in click and r["pe_cm"] is not None and click[r["task_id"]].get("pe_cm") is not None
                  and r["detected_status"] == "ok"]
        errs = [r["det_pixel_err_px"] for r in ok if r.get("det_pixel_err_px") is not None]
        statuses: dict[str, int] = {}
        for r in rs:
            statuses[r["detected_status"]] = statuses.get(r["detected_status"], 0) + 1
        correct = sum(1 for r in rs if r["detected_status"] == r["expected_status"] or
                      (r["group"] == "faint" and r["detected_status"] == "ok"))
        per[a] = {"group": ARTIFACTS[a][0], "expected": ARTIFACTS[a][1], "n": n, "mps": round(100 * len(ok) / n, 2),
                  "correct_pct": round(100 * correct / n, 2), "statuses": statuses,
                  "pe_mean_cm": round(float(np.mean(pes)), 4) if pes else None,
                  "click_pe_mean_cm": round(float(np.mean([c for _, c in paired])), 4) if paired else None,
                  "pe_minus_click_cm": round(float(np.mean([p - c for p, c in paired])), 4) if paired else None,
                  "within_0p5cm_of_click_pct": round(100 * np.mean([abs(p - c) <= 0.5 for p, c in paired]), 2) if paired else None,
                  "det_pixel_err_px_mean": round(float(np.mean(errs)), 3) if errs else None}
    vis = [r for r in rows if r["group"] == "visible"]
    fail = [r for r in rows if r["group"] == "failure"]
    clean = [r for r in rows if r["artifact"] == "clean"]
    acc = {
        "visible_mps": round(100 * np.mean([r["detected_status"] == "ok" for r in vis]), 2) if vis else None,
        "visible_pe_mean_cm": round(float(np.mean([r["pe_cm"] for r in vis if r["pe_cm"] is not None and r["detected_status"] == "ok"])), 4) if vis else None,
        "failure_classification_pct": round(100 * np.mean([r["detected_status"] == r["expected_status"] for r in fail]), 2) if fail else None,
        "clean_false_reject_pct": round(100 * np.mean([r["detected_status"] != "ok" for r in clean]), 2) if clean else None,
        "n_images": len(rows),
    }
    return {"per_artifact": per, "acceptance": acc}


def editsim_markdown(out: dict) -> str:
    f = lambda x, nd=2: "-" if x is None else f"{x:.{nd}f}"  # noqa: E731
    L = ["# Edit simulator: marker detector per artifact", "",
         "A test instrument for the detector, not a model. 'correct' = the detector reported the expected status "
         "(faint: ok or faint_marker).", "",
         "| Artifact | group | expected | N | MPS (%) | correct (%) | PE mean (cm) | click PE (cm) | PE - click (cm) | within 0.5 cm of click (%) | dot px err | statuses |",
         "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    for a, s in out["per_artifact"].items():
        st = ", ".join(f"{k}: {v}" for k, v in sorted(s["statuses"].items()))
        L.append(f"| {a} | {s['group']} | {s['expected']} | {s['n']} | {f(s['mps'], 1)} | {f(s['correct_pct'], 1)} | "
                 f"{f(s['pe_mean_cm'])} | {f(s['click_pe_mean_cm'])} | {f(s['pe_minus_click_cm'])} | "
                 f"{f(s['within_0p5cm_of_click_pct'], 1)} | {f(s['det_pixel_err_px_mean'])} | {st} |")
    a = out["acceptance"]
    L += ["", f"Dot-visible artifacts: MPS {f(a['visible_mps'])} % (target >= 97), PE mean {f(a['visible_pe_mean_cm'])} cm. "
          f"Failure artifacts (no dot, two dots, hallucinated, distorted): right status for {f(a['failure_classification_pct'])} % "
          f"(target >= 90). Clean images wrongly rejected: {f(a['clean_false_reject_pct'])} % (target <= 5). "
          f"{a['n_images']} images, evaluated in {out.get('wall_s', '-')} s.", ""]
    return "\n".join(L)
