#!/usr/bin/env python
"""Speed of the `tabletop` segmenter at 1280x720 (the benchmark's ZED 2i-like object views).

    python scripts/bench_segment.py [--runs 30] [--tasks build/bench-tasks]

Renders object views with the benchmark generator (or reads a generated task set) and times
`segment_tabletop` on a click at each object's centre: p50/p90 per stage and in total, with the
host reference workload of scripts/bench_pipeline.py beside it (a shared VM reads slower at busy
times; compare figures only with their reference).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from scripts.bench_pipeline import host_reference_ms  # noqa: E402


def _views(n: int, tasks: str | None):
    from pipeline.bench.generate import HELD_OBJECTS, GenConfig, held_object_view
    if tasks:
        import json
        from pipeline.task import load_task
        ids = [t["task_id"] for t in json.loads((Path(tasks) / "index.json").read_text())["tasks"]][:n]
        return [load_task(Path(tasks) / i).object for i in ids]
    cfg = GenConfig()
    intr = cfg.intrinsics()
    return [held_object_view(HELD_OBJECTS[i % len(HELD_OBJECTS)], np.random.default_rng([7, i]), cfg, intr)
            for i in range(n)]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=30, help="object views (one timed call each after a warm-up)")
    ap.add_argument("--tasks", default=None, help="a generated task set to read the views from (default: render them)")
    args = ap.parse_args()
    from pipeline.bench.segbench import center_click, iou
    from pipeline.segment import SegmentPrompt
    from pipeline.segment.tabletop import segment_tabletop
    views = _views(args.runs, args.tasks)
    ref0 = host_reference_ms()
    segment_tabletop(views[0].frame, SegmentPrompt(points=[center_click(views[0].mask)]))   # warm-up
    rows, ious = [], []
    for ob in views:
        p = SegmentPrompt(points=[center_click(ob.mask)])
        t0, c0 = time.perf_counter(), time.process_time()
        r = segment_tabletop(ob.frame, p)
        wall, cpu = (time.perf_counter() - t0) * 1e3, (time.process_time() - c0) * 1e3
        rows.append({**r.timings_ms, "wall": wall, "cpu": cpu})
        ious.append(iou(r.mask, ob.mask) if r.mask is not None else 0.0)
    ref1 = host_reference_ms()
    w, h = views[0].frame.width, views[0].frame.height
    print(f"tabletop, click at the object's centre, {len(views)} views at {w}x{h}; host reference workload "
          f"{ref0:.1f} ms before, {ref1:.1f} ms after")
    # cpu: this process's CPU time (all its threads), which other tenants' load does not inflate
    for k in ("plane", "clusters", "refine", "total", "wall", "cpu"):
        a = np.array([r[k] for r in rows])
        print(f"  {k:9s} p50 {np.median(a):7.1f} ms   p90 {np.percentile(a, 90):7.1f} ms")
    print(f"  mean IoU {np.mean(ious):.4f} (min {np.min(ious):.4f})")


if __name__ == "__main__":
    main()
