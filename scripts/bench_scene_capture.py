"""Capture -> scene stored, through the console's API: `POST /api/v1/scenes/capture` on the demo
console (in-process, the simulated vehicle with its camera as a child process), timed from the
request to the stored, validated scene in the reply; with the reply's own split (grab = frame +
pose lookup, store = PNGs + task written and loaded back) and the preview's latency. The render
rate alone is scripts/bench_camera.py.

    python scripts/bench_scene_capture.py [--n 30]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=30)
    args = ap.parse_args()
    from server.testing import ConsoleStartError, demo_console
    try:
        with demo_console("bench-capture-", pose_samples_min=1) as c:
            c.post("/api/v1/scenes/capture", json={})   # first use opens the camera link
            total, grab, store, preview = [], [], [], []
            for _ in range(args.n):
                t = time.perf_counter()
                r = c.post("/api/v1/scenes/capture", json={})
                total.append((time.perf_counter() - t) * 1e3)
                assert r.status_code == 201, r.text
                grab.append(r.json()["timings_ms"]["grab"])
                store.append(r.json()["timings_ms"]["store"])
                time.sleep(0.6)   # past the preview cache's age: each preview renders
                t = time.perf_counter()
                c.get("/api/v1/camera/preview.jpg")
                preview.append((time.perf_counter() - t) * 1e3)
    except ConsoleStartError as e:
        print(e)
        return 1

    def line(name, xs):
        print(f"{name:<44s} p50 {np.percentile(xs, 50):6.1f} ms  p90 {np.percentile(xs, 90):6.1f} ms  max {max(xs):6.1f} ms")
    print(f"{args.n} captures, 640x480, demo console in-process")
    line("capture -> scene stored (POST round trip)", total)
    line("  grab: frame from the sim + pose lookup", grab)
    line("  store: PNGs + task.json written, loaded back", store)
    line("preview.jpg (a fresh render, 320 px JPEG)", preview)
    ok = np.percentile(total, 50) <= 300
    print(f"target p50 <= 300 ms: {'ok' if ok else 'OVER'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
