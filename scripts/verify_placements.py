"""Verification on demo placements: the console (in-process, --demo: the simulated vehicle with
its camera) captures, places at a point by Click, flies, and checks by looking; each placement is
compared with the simulator's true rest position (its `released` event).

    python scripts/verify_placements.py [--n 10] [--data DIR]

Prints one line per placement and the figures the issue asks for: all seen, error_m <= 2 cm,
|p_seen - true rest| <= 1 cm (x, y and z: the true rest is the base point, as P* is)."""
from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

# table-top points the camera sees from the demo's hover, clear of each other (5x8 cm objects), plus
# the red bin and the blue tray
TARGETS_WORLD = [(1.55, 0.28), (1.55, -0.28), (1.25, 0.0), (1.25, -0.45), (1.25, 0.45), (1.9, 0.0),
                 (1.9, -0.45), (1.9, 0.45), (1.55, 0.05), (1.6, -0.5), (1.6, 0.55), (1.3, 0.25)]
TABLE_Z = 0.75


def wait(c, job_id: str, leave: set[str], timeout_s: float = 90.0) -> dict:
    t_end = time.monotonic() + timeout_s
    while True:
        j = c.get(f"/api/v1/jobs/{job_id}").json()
        if j["state"] not in leave:
            return j
        if time.monotonic() > t_end:
            raise TimeoutError(f"job {job_id} stayed {j['state']}")
        time.sleep(0.1)


def released(data: Path) -> list[dict]:
    return [e for e in (json.loads(x) for x in (data / "sim-events.jsonl").read_text().splitlines() if x.strip())
            if e.get("event") == "released"]


def place_once(c, data: Path, target_xy) -> dict:
    from pipeline.geometry import CameraIntrinsics, project_world
    cap = c.post("/api/v1/scenes/capture", json={}).json()
    scene = cap["scene"]
    K, T = CameraIntrinsics.from_dict(scene["intrinsics"]), np.asarray(scene["T_world_cam"])
    uv, _ = project_world(np.array([[target_xy[0], target_xy[1], TABLE_Z]]), K, T)
    n_before = len(released(data))
    r = c.post("/api/v1/jobs", json={"scene_id": scene["id"], "localizer": {
        "name": "click", "config": {"pixel": [float(uv[0, 0]), float(uv[0, 1])]}}})
    if r.status_code != 202:
        return {"target": target_xy, "state": f"refused {r.status_code}", "message": r.json().get("detail")}
    j = wait(c, r.json()["id"], {"created", "localizing", "planned"})
    if j["state"] != "awaiting_confirmation":
        return {"target": target_xy, "state": j["state"], "message": j["message"]}
    c.post(f"/api/v1/jobs/{j['id']}/confirm", json={"plan_revision": j["revision"]})
    j = wait(c, j["id"], {"executing"})
    if j["state"] != "done":
        return {"target": target_xy, "state": j["state"], "message": j["message"]}
    ver = (j.get("execution") or {}).get("verification") or {}
    rel = released(data)
    truth = np.asarray(rel[-1]["rest_p_world"]) if len(rel) > n_before else None
    seen = None if ver.get("p_seen_world") is None else np.asarray(ver["p_seen_world"])
    return {"target": target_xy, "state": j["state"], "p_star": j["p_star_world"], "verification": ver,
            "capture_ms": cap["timings_ms"]["total"],
            "truth": None if truth is None else truth.tolist(),
            "seen_vs_truth_m": None if truth is None or seen is None else float(np.linalg.norm(seen - truth)),
            "seen_vs_truth_xy_m": None if truth is None or seen is None else float(np.linalg.norm((seen - truth)[:2]))}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10)
    ap.add_argument("--data", type=Path, default=None, help="console data folder (default: a temporary one)")
    args = ap.parse_args()
    from fastapi.testclient import TestClient

    from server.app import create_app
    from server.demo import ensure_demo_library
    from server.settings import ServerSettings
    tmp = Path(tempfile.mkdtemp(prefix="verify-placements-"))
    data = args.data or tmp / "data"
    lib = tmp / "scenes"
    ensure_demo_library(lib)
    settings = ServerSettings(data_dir=data, scenes_dir=lib, token="bench", view3d=False, demo=True, cpu_processes=False)
    rows = []
    try:
        with TestClient(create_app(settings), raise_server_exceptions=False) as c:
            c.headers["Authorization"] = "Bearer bench"
            t_end = time.monotonic() + 60
            while not c.get("/api/v1/vehicle").json()["ready"] and time.monotonic() < t_end:
                time.sleep(0.2)
            for i in range(args.n):
                r = place_once(c, data, TARGETS_WORLD[i % len(TARGETS_WORLD)])
                rows.append(r)
                v = r.get("verification") or {}
                print(f"{i + 1:2d} target {r['target']}: {r['state']}; {v.get('message') or r.get('message')}; "
                      f"error_m {v.get('error_m')}; seen vs true rest {_cm(r.get('seen_vs_truth_m'))} "
                      f"(xy {_cm(r.get('seen_vs_truth_xy_m'))}); capture {r.get('capture_ms')} ms", flush=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    done = [r for r in rows if r["state"] == "done"]
    seen = [r for r in done if r["verification"].get("seen")]
    err = np.array([r["verification"]["error_m"] for r in seen])
    vt = np.array([r["seen_vs_truth_m"] for r in seen if r["seen_vs_truth_m"] is not None])
    print(f"\nplacements {len(rows)}, done {len(done)}, seen {len(seen)}")
    if len(seen):
        print(f"error_m (seen vs P*): max {err.max() * 100:.2f} cm, median {np.median(err) * 100:.2f} cm "
              f"(target <= 2 cm): {'ok' if err.max() <= 0.02 else 'OVER'}")
    if len(vt):
        print(f"seen vs the sim's true rest: max {vt.max() * 100:.2f} cm, median {np.median(vt) * 100:.2f} cm "
              f"(target <= 1 cm): {'ok' if vt.max() <= 0.01 else 'OVER'}")
    ok = len(seen) == len(rows) and len(seen) and err.max() <= 0.02 and len(vt) == len(seen) and vt.max() <= 0.01
    return 0 if ok else 1


def _cm(x) -> str:
    return "-" if x is None else f"{x * 100:.2f} cm"


if __name__ == "__main__":
    sys.exit(main())
