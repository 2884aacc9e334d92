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

The image operations themselves live in edit_artifacts.py; this module composes them per artifact,
writes the replay folders and evaluates the detector on them.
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
from .edit_artifacts import (NATIVE_SIZES, NEON, REFRAMINGS, _codec, _colour, _distort, _far_pixel, _fits,  # noqa: F401
                             _hallucinate, _native, _reframed, _shift_zoom, draw_dot, native_size, reframe)
from .localizers import SimClickLocalizer, gt_pixel, task_rng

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


DOT_AT = ("click", "gt")


def dot_pixel(task: PlacementTask, dot_at: str = "click", click_sigma_px: float = 3.0, seed: int = 0) -> tuple[float, float]:
    """Where the simulated editor puts the dot: the GT pixel, or the same task's simulated click."""
    if dot_at == "gt":
        return gt_pixel(task)
    if dot_at == "click":
        return SimClickLocalizer(task, click_sigma_px, seed).localize_sync().pixel
    raise ValueError(f"dot_at must be one of {DOT_AT}, got {dot_at!r}")


NO_DOT = ("no_dot", "reframed_no_dot", "dot_in_margin")   # artifacts whose input-grid image has no dot


def simulate(task: PlacementTask, artifact: str, seed: int = 0, dot_at: str = "click",
             click_sigma_px: float = 3.0) -> tuple[np.ndarray, dict[str, Any]]:
    """(edited image, label) for one task and artifact."""
    if artifact not in ARTIFACTS:
        raise ValueError(f"unknown artifact {artifact!r}")
    rng = task_rng(seed, f"{task.task_id}/{artifact}")
    img = task.scene.color
    w = img.shape[1]
    uv = dot_pixel(task, dot_at, click_sigma_px, seed)
    r = 0.0055 * w   # the dot's radius (px)
    group, expected = ARTIFACTS[artifact]
    out = _dotted(img, artifact, uv, r)
    if artifact in REFRAMINGS or artifact == "dot_in_margin" or artifact.startswith("reframed_"):
        out, info = _reframed_artifact(task, artifact, img, out, uv, r, rng)
    else:
        out, info = _in_frame_artifact(task, artifact, out, uv, r, rng)
    label = {"task_id": task.task_id, "category": task.category, "artifact": artifact, "group": group,
             "expected_status": expected, "dot_at": dot_at,
             "dot_pixel": None if artifact in NO_DOT else [round(uv[0], 2), round(uv[1], 2)],
             "out_size": [int(out.shape[1]), int(out.shape[0])], **info}
    return out, label


def _dotted(img: np.ndarray, artifact: str, uv, r: float) -> np.ndarray:
    """The scene with the artifact's dot (none, tiny, faint or the usual one)."""
    w = img.shape[1]
    if artifact in NO_DOT:
        return img.copy()
    if artifact == "tiny_dot":
        return draw_dot(img, uv, max(2.2, 0.0022 * w))
    if artifact == "faint_dot":
        # a washed-out mark: low-saturation green, half transparent
        return draw_dot(img, uv, r, colour=(120, 200, 110), alpha=0.55)
    return draw_dot(img, uv, r)


def _in_frame_artifact(task: PlacementTask, artifact: str, out: np.ndarray, uv, r: float,
                       rng: np.random.Generator) -> tuple[np.ndarray, dict[str, Any]]:
    """Artifacts that keep the input's framing (possibly resampled to a provider-native size)."""
    h, w = task.scene.color.shape[:2]
    info: dict[str, Any] = {}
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
        size = native_size(artifact.split("_", 1)[1], w, h)
        out = cv2.resize(out, size, interpolation=cv2.INTER_CUBIC)
        info["size"] = list(size)
    elif artifact == "combo_gemini":
        out, info["warp"] = _shift_zoom(out, rng)
        out, info["colour"] = _colour(out, rng)
        size = native_size("gemini", w, h)
        out = cv2.resize(out, size, interpolation=cv2.INTER_CUBIC)
        info["size"] = list(size)
    elif artifact == "combo_qwen":
        out, info["warp"] = _shift_zoom(out, rng)
        size = native_size("qwen", w, h)
        out = _codec(cv2.resize(out, size, interpolation=cv2.INTER_CUBIC), ".webp", 80)
        info["size"], info["quality"] = list(size), 80
    return out, info


def _reframed_artifact(task: PlacementTask, artifact: str, img: np.ndarray, out: np.ndarray, uv, r: float,
                       rng: np.random.Generator) -> tuple[np.ndarray, dict[str, Any]]:
    """Artifacts in another framing: a re-framing kind itself, the dot drawn in the padding, or a
    failure artifact re-framed by a kind that keeps what matters in view."""
    h, w = img.shape[:2]
    info: dict[str, Any] = {}
    if artifact in REFRAMINGS:
        out, info["reframe"] = _reframed(out, artifact, rng, [uv])
        return out, info
    if artifact == "dot_in_margin":
        # letterboxed, and the model drew its marker in the padding: no input pixel is under it
        out, info["reframe"] = _reframed(img, "pad_square", rng, [uv])
        M = np.array(info["reframe"]["M"])
        top = float(M[1, 2])                     # height of the top bar (output px)
        left = float(M[0, 2])
        e_uv = (512.0, top / 2) if top >= left else (left / 2, 512.0)
        out = draw_dot(out, e_uv, r * 1024 / max(w, h))   # the usual dot, at the output's scale
        info["dot_edit_px"] = [round(e_uv[0], 1), round(e_uv[1], 1)]
        return out, info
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
    return out, info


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
