#!/usr/bin/env python
"""Marker detection latency on clean and re-framed edits, and the feature backends compared.

1. detect_marker p50 at 640x480 and 1280x720 on the generated sample task: a clean edit (resized to
   the provider's size, as Nano Banana returns it) and each re-framing (square crop / pad to
   1024x1024, 3:2, 6-10 % zoom, 2-3 degree rotation; each with a colour shift and JPEG). Two rows
   each: from the bare images ("cold"), and from the answer's arrival, the input prepared
   (`prepare_input`, untimed, a fresh one per run) as the model backends do while the call is in
   flight.
2. The registration backends on the re-framings that need keypoints (crop, pad, 3:2) over the first
   N benchmark tasks: error of the dot's position (input px), failures, ms per registration.
3. The whole registration (register_edit: keypoints + flow refinement) on every re-framing over the
   same tasks: error at the dot and the worst error over the part of the input the edit shows
   (input px), which path it took, ms p50.

Usage: python scripts/bench_registration.py [--runs 20] [--tasks /tmp/b100 --n 20]
The clean-edit part runs on older checkouts too (PYTHONPATH=<checkout>), for before/after figures.
"""
from __future__ import annotations

import argparse
import glob
import time

import cv2
import numpy as np


def _p50(f, runs: int, setup=None) -> float:
    ts = []
    for _ in range(runs + 2):
        arg = setup() if setup is not None else None
        t0 = time.perf_counter()
        f() if setup is None else f(arg)
        ts.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(ts[2:]))


def _reframed_jpeg(img: np.ndarray, kind: str, seed: int):
    """The benchmark's re-framed edit of img (colour shift, `kind`, JPEG 80) with the tracked point
    (the image's centre, a little low): (edit, reframe info, uv)."""
    from pipeline.bench.editsim import _codec, _colour, reframe
    uv = (img.shape[1] * 0.5, img.shape[0] * 0.55)
    rng = np.random.default_rng(seed)
    edit, info = reframe(_colour(img, rng)[0], kind, rng, [uv])
    return _codec(edit, ".jpg", 80), info, uv


def whole_registration(tasks, cfg=None, kinds=None) -> dict:
    """register_edit on each re-framing of each task (colour shift + JPEG 80): error at the dot and
    the worst over a 9x9 grid of input points the edit shows (px), kinds taken, ms."""
    from pipeline.bench.editsim import REFRAMINGS
    from pipeline.localize import registration as R
    cfg = cfg or R.RegistrationConfig()
    out = {}
    for kind in kinds or REFRAMINGS:
        dot, worst, ts, paths, res = [], [], [], {}, []
        for i, t in enumerate(tasks):
            img = t.scene.color
            h, w = img.shape[:2]
            edit, info, uv = _reframed_jpeg(img, kind, i)
            t0 = time.perf_counter()
            _, reg = R.register_edit(img, edit, cfg)
            ts.append((time.perf_counter() - t0) * 1e3)
            paths[reg.kind] = paths.get(reg.kind, 0) + 1
            res.append((reg.residual, reg.n_inliers))
            he, we = edit.shape[:2]
            Mt = np.array(info["M"])
            A = np.diag([we / w, he / h]) @ (np.eye(2, 3) if reg.warp is None else reg.warp)
            g = np.stack(np.meshgrid(np.linspace(0.04, 0.96, 9) * w, np.linspace(0.04, 0.96, 9) * h), -1).reshape(-1, 2)
            P = np.hstack([np.vstack([g, [uv]]), np.ones((len(g) + 1, 1))])
            pt = P @ Mt.T
            shown = (pt[:, 0] >= 0) & (pt[:, 0] < we) & (pt[:, 1] >= 0) & (pt[:, 1] < he)
            e = np.hypot(*(P @ A.T - pt).T) / np.sqrt(abs(np.linalg.det(Mt[:, :2])))
            dot.append(e[-1])
            worst.append(e[:-1][shown[:-1]].max())
        out[kind] = {"dot_median": float(np.median(dot)), "dot_p90": float(np.percentile(dot, 90)),
                     "worst_median": float(np.median(worst)), "worst_max": float(np.max(worst)),
                     "ms_p50": float(np.median(ts)), "paths": paths, "worst": [round(float(v), 2) for v in worst],
                     "residual_inliers": res}
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--tasks", default=None, help="benchmark task set for the backend comparison")
    ap.add_argument("--n", type=int, default=20)
    args = ap.parse_args()
    from pipeline.bench.sample import make_sample_task
    from pipeline.geometry import project_world
    from pipeline.localize.marker import detect_marker
    try:
        from pipeline.localize.marker import prepare_input
    except ImportError:  # an older checkout: cold figures only
        prepare_input = None
    try:
        from pipeline.bench.editsim import REFRAMINGS, _codec, _colour, reframe
    except ImportError:  # an older checkout: clean edits only
        REFRAMINGS = ()
    from pipeline.bench.editsim import draw_dot

    import os
    import sys
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from bench_pipeline import host_reference_ms
    print(f"host reference workload {host_reference_ms():.1f} ms (scripts/bench_pipeline.py; lower = faster host now)")
    for w, h in ((640, 480), (1280, 720)):
        task = make_sample_task(w, h)
        img = task.scene.color
        uv, _ = project_world(task.p_gt_world, task.scene.intrinsics, task.scene.T_world_cam)
        uv = (float(uv[0, 0]), float(uv[0, 1]))
        dotted = draw_dot(img, uv, 0.0055 * w)
        clean = cv2.resize(dotted, (1184, 864) if w == 640 else (1376, 768))
        edits = {"clean": clean}
        for kind in REFRAMINGS:
            rng = np.random.default_rng(0)
            shifted, _ = _colour(dotted, rng)
            out, _ = reframe(shifted, kind, rng, [uv])
            edits[kind] = _codec(out, ".jpg", 80)
        cold, warm = [], []
        for kind, out in edits.items():
            det = detect_marker(img, out)
            tag = "" if str(det.status) == "ok" else f" [{det.status}]"
            path = "" if kind == "clean" else f" ({det.registration.kind})"
            cold.append(f"{kind} {_p50(lambda: detect_marker(img, out), args.runs):.1f}{path}{tag}")
            if prepare_input is not None:
                warm.append(f"{kind} {_p50(lambda p: detect_marker(p, out), args.runs, lambda: prepare_input(img)):.1f}")
        print(f"detect_marker p50 ms {w}x{h} cold: " + ", ".join(cold))
        if warm:
            print(f"detect_marker p50 ms {w}x{h} input prepared during the call: " + ", ".join(warm))
    print(f"host reference workload {host_reference_ms():.1f} ms")

    if not REFRAMINGS or not args.tasks:
        return
    from pipeline.localize import registration as R
    from pipeline.task import load_task
    tasks = [load_task(d) for d in sorted(glob.glob(f"{args.tasks}/[0-9]*"))[: args.n]]
    for kind in ("crop_square", "pad_square", "reframe_3_2"):
        for feat in R.FEATURES:
            cfg = R.RegistrationConfig(features=feat)
            errs, ts, fails = [], [], 0
            for i, t in enumerate(tasks):
                img = t.scene.color
                out, info, uv = _reframed_jpeg(img, kind, i)
                t0 = time.perf_counter()
                M, _ = R.feature_similarity(img, out, cfg)
                ts.append((time.perf_counter() - t0) * 1e3)
                if M is None:
                    fails += 1
                    continue
                Mt = np.array(info["M"])
                p = np.array([uv[0], uv[1], 1.0])
                errs.append(float(np.hypot(*(M @ p - Mt @ p)) / np.sqrt(abs(np.linalg.det(Mt[:, :2])))))
            print(f"{kind:12s} {feat}: keypoint similarity error at the dot (input px) median "
                  f"{np.median(errs) if errs else float('nan'):.2f}, p90 {np.percentile(errs, 90) if errs else float('nan'):.2f}; "
                  f"failed {fails}/{len(tasks)}; {np.median(ts):.1f} ms p50")
    for kind, r in whole_registration(tasks).items():
        print(f"{kind:12s} register_edit: error at the dot median {r['dot_median']:.2f}, p90 {r['dot_p90']:.2f} px; "
              f"worst over what the edit shows median {r['worst_median']:.2f}, max {r['worst_max']:.2f} px; "
              f"{r['ms_p50']:.1f} ms p50; {r['paths']}")


if __name__ == "__main__":
    main()
