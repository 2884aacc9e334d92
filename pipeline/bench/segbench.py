"""Segmentation benchmark: a segmenter on the benchmark's generated object views, scored against
their rendered masks (the ground truth), and the placement it leads to.

Prompts are simulated: `click` = the ground-truth mask's centre (the mask pixel farthest from its
border, i.e. the distance transform's maximum: the centroid of a concave mask can lie outside
it), `box` = the mask's bounding box grown by `box_pad_px`. The placement check runs the `gt`
localizer (the ground-truth pixel) twice per task, with the ground-truth mask and with the
segmented one, and compares their placement errors.
"""
from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ..errors import Status
from ..segment import SegmentPrompt, get_segmenter


def center_click(mask: np.ndarray) -> tuple[float, float]:
    dt = cv2.distanceTransform(np.pad(mask.astype(np.uint8), 1), cv2.DIST_L2, 5)[1:-1, 1:-1]
    v, u = np.unravel_index(int(np.argmax(dt)), dt.shape)
    return float(u), float(v)


def bbox_prompt(mask: np.ndarray, pad_px: float = 4.0) -> tuple[float, float, float, float]:
    vv, uu = np.nonzero(mask)
    H, W = mask.shape
    return (max(0.0, uu.min() - pad_px), max(0.0, vv.min() - pad_px), min(W - 1.0, uu.max() + 1 + pad_px),
            min(H - 1.0, vv.max() + 1 + pad_px))


def iou(a: np.ndarray, b: np.ndarray) -> float:
    u = np.logical_or(a, b).sum()
    return float(np.logical_and(a, b).sum() / u) if u else 0.0


def _run(seg, frame, prompt):
    import asyncio
    return asyncio.run(seg.segment(frame, prompt))


def evaluate_segmenter(tasks_dir: str | Path, backend: str = "tabletop", modes=("click", "box"), config: dict | None = None,
                       limit: int | None = None, placement: bool = True, box_pad_px: float = 4.0,
                       progress: bool = False) -> dict[str, Any]:
    from ..place import place_task
    from ..task import ObjectObservation, load_task
    root = Path(tasks_dir)
    ids = [t["task_id"] for t in json.loads((root / "index.json").read_text())["tasks"]]
    if limit:
        ids = ids[:limit]
    seg = get_segmenter(backend, **(config or {}))
    rows = []
    it = ids
    if progress:
        from tqdm import tqdm
        it = tqdm(ids, desc=f"segment {backend}", unit="task")
    for tid in it:
        task = load_task(root / tid)
        gt = task.object.mask
        frame = task.object.frame
        row: dict[str, Any] = {"task_id": tid, "category": task.category,
                               "object": (task.ground_truth or {}).get("object_name"),
                               "view_px": [frame.width, frame.height], "gt_area_px": int(gt.sum())}
        for mode in modes:
            prompt = SegmentPrompt(points=[center_click(gt)]) if mode == "click" else SegmentPrompt(box=bbox_prompt(gt, box_pad_px))
            t0 = time.perf_counter()
            res = _run(seg, frame, prompt)
            wall = (time.perf_counter() - t0) * 1e3
            row[mode] = {"status": str(res.status), "iou": round(iou(res.mask, gt), 4) if res.mask is not None else 0.0,
                         "ms": round(res.timings_ms.get("total", wall), 2), "wall_ms": round(wall, 2),
                         "message": res.message if not res.ok else "", "prompt": prompt.to_json()}
            if mode == "click" and placement and res.ok and task.ground_truth and task.ground_truth.get("pixel"):
                px = task.ground_truth["pixel"]
                a = place_task(task, pixel=px)
                seg_task = _with_mask(task, res.mask, ObjectObservation)
                b = place_task(seg_task, pixel=px)
                pg = task.p_gt_world
                row["placement"] = {
                    "gt_mask_status": str(a.status), "seg_mask_status": str(b.status),
                    "pe_gt_mask_cm": _pe(a, pg), "pe_seg_mask_cm": _pe(b, pg)}
        rows.append(row)
    return {"backend": backend, "n": len(rows), "rows": rows, "summary": summarize(rows, modes)}


def _with_mask(task, mask, ObjectObservation):
    from dataclasses import replace
    return replace(task, object=ObjectObservation(frame=task.object.frame, mask=mask))


def _pe(res, p_gt) -> float | None:
    if res.p_star_world is None or p_gt is None:
        return None
    return round(float(np.linalg.norm(res.p_star_world - p_gt) * 100), 4)


def summarize(rows: list[dict], modes=("click", "box")) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for mode in modes:
        ious = np.array([r[mode]["iou"] for r in rows if mode in r])
        ms = np.array([r[mode]["ms"] for r in rows if mode in r and r[mode]["status"] == "ok"])
        by_cat: dict[str, list] = {}
        by_obj: dict[str, list] = {}
        for r in rows:
            by_cat.setdefault(r["category"] or "?", []).append(r[mode]["iou"])
            by_obj.setdefault(r["object"] or "?", []).append(r[mode]["iou"])
        out[mode] = {"mean_iou": round(float(ious.mean()), 4) if len(ious) else None,
                     "min_iou": round(float(ious.min()), 4) if len(ious) else None,
                     "ok_pct": round(100 * float(np.mean([r[mode]["status"] == str(Status.OK) for r in rows])), 2),
                     "by_category": {k: round(float(np.mean(v)), 4) for k, v in sorted(by_cat.items())},
                     "by_object": {k: round(float(np.mean(v)), 4) for k, v in sorted(by_obj.items())},
                     "ms_p50": round(float(np.median(ms)), 2) if len(ms) else None,
                     "ms_p90": round(float(np.percentile(ms, 90)), 2) if len(ms) else None}
    pl = [r["placement"] for r in rows if "placement" in r]
    if pl:
        d = [abs(p["pe_seg_mask_cm"] - p["pe_gt_mask_cm"]) for p in pl
             if p["pe_seg_mask_cm"] is not None and p["pe_gt_mask_cm"] is not None]
        out["placement"] = {"n": len(pl), "both_ok": sum(p["gt_mask_status"] == "ok" and p["seg_mask_status"] == "ok" for p in pl),
                            "pe_gt_mask_mean_cm": round(float(np.mean([p["pe_gt_mask_cm"] for p in pl if p["pe_gt_mask_cm"] is not None])), 4),
                            "pe_seg_mask_mean_cm": round(float(np.mean([p["pe_seg_mask_cm"] for p in pl if p["pe_seg_mask_cm"] is not None])), 4),
                            "pe_abs_diff_max_cm": round(float(max(d)), 4) if d else None,
                            "within_0p2_cm": sum(x <= 0.2 for x in d),
                            # positive = the segmented mask placed worse than the ground-truth mask
                            "pe_seg_minus_gt_max_cm": round(float(max(p["pe_seg_mask_cm"] - p["pe_gt_mask_cm"] for p in pl
                                                                      if p["pe_seg_mask_cm"] is not None
                                                                      and p["pe_gt_mask_cm"] is not None)), 4) if d else None,
                            "pe_abs_diff_mean_cm": round(float(np.mean(d)), 4) if d else None}
    return out


def markdown(doc: dict) -> str:
    s = doc["summary"]
    L = [f"# Segmentation: `{doc['backend']}` on {doc['n']} generated object views", ""]
    for mode in ("click", "box"):
        if mode not in s:
            continue
        m = s[mode]
        L += [f"## {mode}", "", f"mean IoU **{m['mean_iou']}** (min {m['min_iou']}), ok {m['ok_pct']} %, "
              f"time p50 {m['ms_p50']} ms (p90 {m['ms_p90']})", "",
              "| category | mean IoU |", "|---|---:|"] + [f"| {k} | {v} |" for k, v in m["by_category"].items()] + [
              "", "| object | mean IoU |", "|---|---:|"] + [f"| {k} | {v} |" for k, v in m["by_object"].items()] + [""]
    if "placement" in s:
        p = s["placement"]
        L += ["## placement (gt localizer)", "", f"PE mean with the gt mask {p['pe_gt_mask_mean_cm']} cm, with the segmented "
              f"mask {p['pe_seg_mask_mean_cm']} cm; |difference| mean {p['pe_abs_diff_mean_cm']} cm, max "
              f"{p['pe_abs_diff_max_cm']} cm over {p['n']} tasks ({p['both_ok']} placed in both); within 0.2 cm: "
              f"{p['within_0p2_cm']}; the segmented mask placed worse than the gt mask by at most "
              f"{p['pe_seg_minus_gt_max_cm']} cm", ""]
    return "\n".join(L)
