"""Go to a viewpoint on the demo console (in-process, the simulated vehicle over UDP): for each of a
few targets around the hover point, `POST /vehicle/goto` then confirm, and print the planned
duration, the wall time from confirm to `done`, and the body's end error against the target (the
vehicle's own telemetry).

    python scripts/bench_goto.py [--n 4]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

OFFSETS_M = [(0.4, -0.3, 0.2), (-0.4, 0.3, -0.2), (1.0, 0.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 0.6, 0.3), (0.0, -0.6, -0.3)]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=4)
    args = ap.parse_args()
    from server.testing import demo_console
    with demo_console("bench-goto-") as c:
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
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
