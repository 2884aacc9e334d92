"""Capture -> scene stored, through the console's API: `POST /api/v1/scenes/capture` on the demo
console (in-process, the simulated vehicle with its camera as a child process), timed from the
request to the stored, validated scene in the reply; with the reply's own split (grab = frame +
pose lookup, store = PNGs + task written and loaded back) and the preview's latency. The render
rate alone is scripts/bench_camera.py.

    python scripts/bench_scene_capture.py [--n 30]
"""
from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=30)
    args = ap.parse_args()
    from fastapi.testclient import TestClient

    from server.app import create_app
    from server.demo import ensure_demo_library
    from server.settings import ServerSettings
    tmp = Path(tempfile.mkdtemp(prefix="bench-capture-"))
    try:
        ensure_demo_library(tmp / "scenes")
        settings = ServerSettings(data_dir=tmp / "data", scenes_dir=tmp / "scenes", token="bench", view3d=False,
                                  demo=True, cpu_processes=False)
        with TestClient(create_app(settings), raise_server_exceptions=False) as c:
            c.headers["Authorization"] = "Bearer bench"
            t_end = time.monotonic() + 60
            while not (c.get("/api/v1/vehicle").json()["ready"] and c.get("/api/v1/camera").json()["pose_samples"]):
                if time.monotonic() > t_end:
                    print("the demo vehicle did not come up")
                    return 1
                time.sleep(0.2)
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
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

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
