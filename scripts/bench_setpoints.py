#!/usr/bin/env python
"""Setpoint-stream benchmark: full simulated placements (MAVSDK -> simulated PX4 over UDP on
127.0.0.1) measuring the offboard setpoint stream over the whole placement.

    python scripts/bench_setpoints.py [--runs 3] [--rate-hz 20] [--json]

Per run it reports, from the executor (send instants on the streaming thread):
rate_hz, interval p99 and max gap; from the vehicle (sim receive instants, which include MAVSDK's
own resends and the sim's scheduling): the same three; the release error, flight duration. It also
measures the host's scheduling jitter with a bare 20 Hz sleeping thread just before each run, so
a loaded machine shows up as such and is not mistaken for the executor's fault.
Targets: >= 20 Hz, p99 <= 60 ms, no gap > 250 ms; release within 3 cm; flight < 60 s.
"""
from __future__ import annotations

import argparse
import asyncio
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from vehicle.demo_plan import simple_placement_plan  # noqa: E402
from vehicle.executor import Executor, interval_stats  # noqa: E402
from vehicle.profile import executor_config, load_profile  # noqa: E402


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def host_jitter(duration_s: float = 3.0, rate_hz: float = 20.0) -> dict:
    """Lateness of a bare thread sleeping to absolute deadlines: the floor any streamer sits on."""
    late: list[float] = []

    def run():
        t0 = time.monotonic()
        for k in range(1, int(duration_s * rate_hz) + 1):
            dl = t0 + k / rate_hz
            time.sleep(max(0.0, dl - time.monotonic()))
            late.append(time.monotonic() - dl)

    th = threading.Thread(target=run)
    th.start()
    th.join()
    a = np.asarray(late) * 1e3
    return {"lateness_p99_ms": round(float(np.percentile(a, 99)), 1), "lateness_max_ms": round(float(a.max()), 1)}


def cpu_times() -> list[int]:
    return [int(x) for x in open("/proc/stat").readline().split()[1:9]]


async def one_run(rate_hz: float, p_star, events_path: Path) -> dict:
    port = free_port()
    sim = subprocess.Popen([sys.executable, "-m", "vehicle.sim", "--port", str(port), "--start", "hover",
                            "--events", str(events_path)], cwd=ROOT, stderr=subprocess.DEVNULL)
    try:
        ex = Executor(executor_config(load_profile("sim"), {"connection.url": f"udpin://127.0.0.1:{port}",
                                                              "stream.setpoint_rate_hz": rate_hz}))
        async with ex:
            await ex.connect()
            plan = simple_placement_plan(p_star)
            res = await ex.execute(plan)
            st = ex.streamer
            priority = st.priority if st else "-"
            wake_p99_ms = round(float(np.percentile(st.wake_lateness_s, 99) * 1e3), 1) if st and st.wake_lateness_s else None
    finally:
        sim.terminate()
        sim.wait(5)
    evs = [json.loads(x) for x in events_path.read_text().splitlines() if x.strip()]
    stopped = next((e for e in evs if e["event"] == "stopped"), {})
    released = next((e for e in evs if e["event"] == "released"), None)
    sim_err = None
    if released:
        sim_err = float(np.linalg.norm(np.asarray(released["p_gripper_world"]) - plan.release_p_world))
    return {"status": str(res.status), "flight_s": round(res.duration_s, 2),
            "executor": {"rate_hz": round(res.sent_rate_hz, 2), "p99_ms": round(res.sent_interval_p99_ms, 1),
                         "max_gap_ms": round(res.sent_max_gap_ms, 1), "sent": res.setpoints_sent,
                         "wake_lateness_p99_ms": wake_p99_ms},
            # what the executor measured from the vehicle's echo (the sim echoes at 50 Hz: 20 ms resolution)
            "echo": {"rate_hz": round(res.setpoint_rate_hz, 2), "p99_ms": round(res.setpoint_interval_p99_ms, 1),
                     "max_gap_ms": round(res.max_gap_ms, 1), "at": res.setpoint_measured_at},
            "vehicle": {"rate_hz": stopped.get("rate_hz"), "p99_ms": stopped.get("interval_p99_ms"),
                        "max_gap_ms": stopped.get("max_gap_ms"), "received": stopped.get("setpoints")},
            "release_error_m": {"executor": res.release_error_m, "sim_truth": None if sim_err is None else round(sim_err, 4)},
            "stream_priority": priority}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--rate-hz", type=float, default=20.0)
    ap.add_argument("--p-star", type=float, nargs=3, default=(1.0, 0.5, 0.4))
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.runs):
            jitter = host_jitter()
            c0 = cpu_times()
            r = asyncio.run(one_run(args.rate_hz, args.p_star, Path(tmp) / f"ev{i}.jsonl"))
            c1 = cpu_times()
            d = np.subtract(c1, c0)
            r["host"] = {**jitter, "busy_pct": round(100.0 * (1 - (d[3] + d[4]) / max(d.sum(), 1)), 1),
                         "steal_pct": round(100.0 * d[7] / max(d.sum(), 1), 1), "loadavg": os.getloadavg()[0]}
            runs.append(r)
            if not args.json:
                e, v = r["executor"], r["vehicle"]
                print(f"run {i + 1}: {r['status']:>5} flight {r['flight_s']:5.1f} s | executor {e['rate_hz']:5.2f} Hz "
                      f"p99 {e['p99_ms']:5.1f} ms max {e['max_gap_ms']:5.1f} ms | vehicle {v['rate_hz']} Hz p99 {v['p99_ms']} ms "
                      f"max {v['max_gap_ms']} ms | echo {r['echo']['rate_hz']} Hz p99 {r['echo']['p99_ms']} max {r['echo']['max_gap_ms']} | release err {r['release_error_m']['sim_truth']} m | host busy "
                      f"{r['host']['busy_pct']}% bare-thread p99 lateness {r['host']['lateness_p99_ms']} ms", flush=True)
    ok = all(r["status"] == "done" and r["executor"]["rate_hz"] >= 19.9 and r["executor"]["p99_ms"] <= 60
             and r["executor"]["max_gap_ms"] <= 250 and (r["release_error_m"]["sim_truth"] or 1) <= 0.03
             and r["flight_s"] < 60 for r in runs)
    summary = {"runs": runs, "rate_hz_target": args.rate_hz, "all_targets_met": ok}
    if args.json:
        print(json.dumps(summary, indent=1))
    else:
        print("all targets met" if ok else "some targets NOT met (see the host figures: a loaded machine stalls every thread)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
