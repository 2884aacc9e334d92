"""Go to a viewpoint on the demo console (in-process, the simulated vehicle over UDP): for each of a
few targets around the hover point, `POST /vehicle/goto` then confirm, and print the planned
duration, the wall time from confirm to `done`, and the body's end error against the target (the
vehicle's own telemetry).

    python scripts/bench_goto.py [--n 4]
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

OFFSETS_M = [(0.4, -0.3, 0.2), (-0.4, 0.3, -0.2), (1.0, 0.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 0.6, 0.3), (0.0, -0.6, -0.3)]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=4)
    args = ap.parse_args()
    from fastapi.testclient import TestClient

    from server.app import create_app
    from server.demo import ensure_demo_library
    from server.settings import ServerSettings
    tmp = Path(tempfile.mkdtemp(prefix="bench-goto-"))
    try:
        ensure_demo_library(tmp / "scenes")
        settings = ServerSettings(data_dir=tmp / "data", scenes_dir=tmp / "scenes", token="bench", view3d=False,
                                  demo=True, cpu_processes=False)
        with TestClient(create_app(settings), raise_server_exceptions=False) as c:
            c.headers["Authorization"] = "Bearer bench"
            t_end = time.monotonic() + 60
            while not c.get("/api/v1/vehicle").json()["ready"]:
                assert time.monotonic() < t_end, "the demo vehicle did not come up"
                time.sleep(0.2)
            time.sleep(1.0)
            errs = []
            for k in range(args.n):
                p0 = np.asarray(c.get("/api/v1/vehicle").json()["p_body_world"])
                target = p0 + np.asarray(OFFSETS_M[k % len(OFFSETS_M)])
                mv = c.post("/api/v1/vehicle/goto", json={"position_m": target.tolist()}).json()
                t0 = time.monotonic()
                c.post(f"/api/v1/vehicle/goto/{mv['id']}/confirm")
                while (m := c.get("/api/v1/vehicle").json()["move"])["state"] == "flying":
                    time.sleep(0.05)
                wall = time.monotonic() - t0
                time.sleep(0.5)
                err = float(np.linalg.norm(np.asarray(c.get("/api/v1/vehicle").json()["p_body_world"]) - target))
                errs.append(err)
                print(f"move {k}: {mv['distance_m']:.2f} m, planned {mv['duration_s']:.1f} s, confirm -> {m['state']} "
                      f"{wall:.1f} s, end error {err * 100:.1f} cm")
            print(f"end error: max {max(errs) * 100:.1f} cm, median {np.median(errs) * 100:.1f} cm over {len(errs)} moves")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
