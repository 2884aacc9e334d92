"""`aermani-place capture` from a recording at 640x480: p50 / p90 / max of one capture (open the
recording and index its topics, match colour/depth/pose, decode the two images, write the task
directory), in process, at random --at across the recording; and the whole command as a process
(Python start and imports included) for a few runs. Recordings are written first from the real
frames of ../shared/data/rgbd-real (tests/vehicle/camera/recordings.py): a ROS 1 bag, a ROS 2 bag
(sqlite3 and mcap storage), a bare MCAP, of --seconds at 30 Hz colour + depth and 100 Hz pose.

    PYTHONPATH=. python scripts/bench_capture.py [--seconds 10] [--runs 30] [--cores 1]
"""
from __future__ import annotations

import argparse
import contextlib
import io
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def pct(xs, q):
    return float(np.percentile(np.asarray(xs) * 1000.0, q))


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=10.0, help="length of each recording (30 Hz colour + depth)")
    ap.add_argument("--runs", type=int, default=30)
    ap.add_argument("--process-runs", type=int, default=3)
    ap.add_argument("--cores", type=int, default=1, help="CPU cores the process may use (sched_setaffinity)")
    ap.add_argument("--data", type=Path, default=Path(os.environ.get("AERMANI_SHARED_DATA", ROOT.parent / "shared" / "data"))
                    / "rgbd-real")
    a = ap.parse_args()
    os.sched_setaffinity(0, sorted(os.sched_getaffinity(0))[: a.cores])
    from cli import main as cli_main
    from tests.vehicle.camera import recordings as R

    n = int(a.seconds * 30)
    sc = R.real_scene(a.data, n=n)
    tmp = Path(tempfile.mkdtemp(prefix="bench-capture-"))
    profile = str(ROOT / "vehicle" / "profiles" / "lab-mocap.example.toml")
    recs = {"ROS 1 bag (Odometry)": (R.write_ros1(tmp / "r1.bag", sc), []),
            "ROS 2 bag sqlite3 (PoseStamped)": (R.write_ros2(tmp / "r2", sc, "pose_body"), ["--profile", profile]),
            "ROS 2 bag mcap (TF)": (R.write_ros2(tmp / "r2m", sc, "tf_camera", storage="mcap"), []),
            "MCAP (PX4 VehicleOdometry)": (R.write_mcap(tmp / "r.mcap", sc, "px4"), ["--profile", profile])}
    rng = np.random.default_rng(0)
    span = sc.colour_t[-1] - sc.colour_t[0]
    print(f"capture at 640x480 from {a.seconds:.0f} s recordings ({n} colour + {n} depth images, "
          f"{len(sc.pose_t)} poses), {a.runs} runs each, {a.cores} core(s)")
    for j, (name, (path, flags)) in enumerate(recs.items()):
        size_mb = sum(f.stat().st_size for f in ([path] if path.is_file() else path.rglob("*"))) / 1e6
        ts = []
        for k in range(a.runs):
            out = tmp / f"out-{j}-{k}"
            t0 = time.perf_counter()
            with contextlib.redirect_stdout(io.StringIO()):
                rc = cli_main(["capture", str(path), "--at", f"{rng.uniform(0, span):.4f}", "--out", str(out), *flags,
                           "--json"])
            ts.append(time.perf_counter() - t0)
            assert rc == 0, f"capture from {path} failed"
        proc = []
        for k in range(a.process_runs):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "cli", "capture", str(path), "--at", "1.0", "--out",
                            str(tmp / f"p-{j}-{k}"), *flags], check=True, cwd=ROOT, capture_output=True,
                           env={**os.environ, "PYTHONPATH": str(ROOT)})
            proc.append(time.perf_counter() - t0)
        print(f"  {name:34s} {size_mb:7.1f} MB   in process p50 {pct(ts, 50):6.1f} ms  p90 {pct(ts, 90):6.1f}  "
              f"max {pct(ts, 100):6.1f}   whole command p50 {pct(proc, 50):6.0f} ms")
    import shutil
    shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
