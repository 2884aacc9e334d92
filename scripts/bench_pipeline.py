#!/usr/bin/env python
"""Stages 2-6 latency (marker path) at 640x480 and 1280x720 on the generated sample task.

Prints p50/p90 per stage and in total, plus the cost of the alternative scene representation
(a python-fcl BVH of the triangulated depth mesh) that scene_model.py argues against.
Usage: python scripts/bench_pipeline.py [--runs 30]
"""
from __future__ import annotations

import argparse
import time

import cv2
import numpy as np


def depth_mesh_bvh(frame, stride: int):
    """Triangulated depth image (every stride-th pixel) in world, as an FCL BVH; returns build ms."""
    import fcl
    from pipeline.geometry import back_project, transform_points
    d = frame.depth_m[::stride, ::stride]
    h, w = d.shape
    vv, uu = np.mgrid[0:h, 0:w]
    p = transform_points(frame.T_world_cam, back_project(uu.ravel() * stride, vv.ravel() * stride, d.ravel(), frame.intrinsics))
    idx = np.arange(h * w).reshape(h, w)
    a, b, c, e = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    tris = np.concatenate([np.stack([a, b, c], 1), np.stack([b, e, c], 1)])
    ok = (d.ravel()[tris] > 0).all(1)
    tris = tris[ok].astype(np.int32)
    t0 = time.perf_counter()
    m = fcl.BVHModel()
    m.beginModel(len(p), len(tris))
    m.addSubModel(p, tris)
    m.endModel()
    return (time.perf_counter() - t0) * 1e3, len(tris)


def host_reference_ms() -> float:
    """A fixed CPU workload (blur, sort, small matmuls), median of 5: the same code reads slower
    when the host is slow (a shared VM's neighbours), so a figure comes with the speed of the
    machine at the time it was taken."""
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (720, 1280, 3), np.uint8)
    v = rng.random(300_000)
    m = rng.random((200, 200))
    ts = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(4):
            cv2.GaussianBlur(img, (0, 0), 2.0)
        np.sort(v)
        for _ in range(10):
            m @ m
        ts.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(ts))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=30)
    args = ap.parse_args()
    from pipeline.bench.sample import make_sample_task
    from pipeline.geometry import project_world
    from pipeline.place import STAGES, place_task
    from pipeline.scene_model import build_scene_model

    print(f"stages 2-6, marker path, {args.runs} runs each (ms); host reference workload {host_reference_ms():.1f} ms")
    for w, h in ((640, 480), (1280, 720)):
        task = make_sample_task(w, h)
        uv, _ = project_world(task.p_gt_world, task.scene.intrinsics, task.scene.T_world_cam)
        edited = task.scene.color.copy()
        cv2.circle(edited, (int(uv[0, 0]), int(uv[0, 1])), max(3, w // 100), (57, 255, 20), -1, cv2.LINE_AA)
        edited = cv2.resize(edited, (1184, 864) if w == 640 else (1376, 768))  # as Nano Banana returns them
        rows = []
        for _ in range(args.runs + 2):
            r = place_task(task, edited=edited)
            assert r.ok, r.message
            rows.append(r.timings_ms)
        rows = rows[2:]  # warm-up
        cols = list(STAGES) + ["total"]
        t = {k: np.array([row[k] for row in rows]) for k in cols}
        print(f"{w}x{h}: " + "  ".join(f"{k} {np.percentile(t[k], 50):.1f}" for k in cols)
              + f"  | total p90 {np.percentile(t['total'], 90):.1f}")
        t0 = time.perf_counter()
        for _ in range(5):
            build_scene_model(task.scene)
        hm_ms = (time.perf_counter() - t0) / 5 * 1e3
        bvh_ms, ntri = depth_mesh_bvh(task.scene, stride=max(1, w // 320))
        print(f"   host reference workload now {host_reference_ms():.1f} ms")
        print(f"   scene geometry: height map {hm_ms:.1f} ms vs python-fcl BVH of the depth mesh "
              f"({ntri} triangles) {bvh_ms:.1f} ms to build")


if __name__ == "__main__":
    main()
