#!/usr/bin/env python3
"""Console API figures (issue targets in brackets):

  override -> new plan revision stored, server-side p50 on a 1280x720 scene   [<= 200 ms]
  create (click with a pixel) -> awaiting_confirmation p50                    [<= 300 ms]
  20 concurrent model jobs against an emulator with 2 s latency vs one job    [well under 2x]
  GET /api/v1/jobs/{id} latency meanwhile, p99                                [<= 50 ms]

    python scripts/bench_console.py [--runs 30] [--latency-s 2] [--jobs 20]

The first two run in-process through the ASGI app (everything the server does, no network);
the concurrency run starts a real `aermani-place serve` and a Gemini wire-format emulator in its
own process, both on 127.0.0.1.
"""
from __future__ import annotations

import argparse
import asyncio
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
TOKEN = "bench-token-0123456789"


def pct(a, q):
    return float(np.percentile(np.asarray(a), q))


def host_reference_ms() -> float:
    """A fixed numpy/OpenCV workload: read beside the figures, the host's speed right now."""
    import cv2
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (720, 1280, 3), np.uint8)
    t0 = time.perf_counter()
    for _ in range(5):
        cv2.GaussianBlur(img, (9, 9), 2.0)
        np.sort(rng.random(200_000))
    return (time.perf_counter() - t0) * 1e3


def in_process(runs: int, scenes: Path, data: Path) -> dict:
    from fastapi.testclient import TestClient

    from pipeline.bench.localizers import gt_pixel
    from pipeline.task import load_task
    from server.app import create_app
    from server.settings import ServerSettings
    app = create_app(ServerSettings(data_dir=data, scenes_dir=scenes, token=TOKEN, view3d=False))
    H = {"Authorization": f"Bearer {TOKEN}"}
    sid = "demo-direct-surface"
    u, v = gt_pixel(load_task(scenes / sid))
    out = {}
    with TestClient(app) as c:
        # warm-up: loads the scene, builds its scene model once (cached per scene afterwards)
        j = c.post("/api/v1/jobs", json={"scene_id": sid}, headers=H).json()
        c.post(f"/api/v1/jobs/{j['id']}/override", json={"pixel": [u, v]}, headers=H)
        ov = []
        for i in range(runs):
            px = [u + (i % 5) - 2, v + (i % 3) - 1]
            t0 = time.perf_counter()
            r = c.post(f"/api/v1/jobs/{j['id']}/override", json={"pixel": px}, headers=H)
            ov.append((time.perf_counter() - t0) * 1e3)
            assert r.status_code == 200 and r.json()["revision"] == i + 2, r.text
        out["override_ms"] = ov
        cr = []
        for i in range(runs):
            t0 = time.perf_counter()
            j = c.post("/api/v1/jobs", json={"scene_id": sid, "localizer": {"name": "click", "config": {"pixel": [u, v]}}},
                       headers=H).json()
            while j["state"] not in ("awaiting_confirmation", "failed"):
                j = c.get(f"/api/v1/jobs/{j['id']}").json()
            cr.append((time.perf_counter() - t0) * 1e3)
            assert j["state"] == "awaiting_confirmation"
        out["create_click_ms"] = cr
    return out


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def _concurrent(base: str, n: int, sid: str) -> tuple[float, list[float]]:
    import httpx
    H = {"Authorization": f"Bearer {TOKEN}"}
    gets: list[float] = []
    async with httpx.AsyncClient(base_url=base, headers=H, timeout=60) as c:
        t0 = time.perf_counter()
        rs = await asyncio.gather(*[c.post("/api/v1/jobs", json={"scene_id": sid, "localizer": {"name": "gemini"}}) for _ in range(n)])
        ids = [r.json()["id"] for r in rs]
        pending = set(ids)
        probe = ids[0]
        while pending:
            t1 = time.perf_counter()
            r = await c.get(f"/api/v1/jobs/{probe}")
            gets.append((time.perf_counter() - t1) * 1e3)
            if r.json()["state"] in ("awaiting_confirmation", "failed"):
                pending.discard(probe)
                probe = next(iter(pending), None)
                if probe is None:
                    break
            await asyncio.sleep(0.02)
        wall = time.perf_counter() - t0
        states = [(await c.get(f"/api/v1/jobs/{i}")).json()["state"] for i in ids]
        assert all(s == "awaiting_confirmation" for s in states), states
    return wall, gets


def tree_cpu_s(root_pid: int) -> float:
    """CPU seconds (user + system) used so far by a process and every live descendant (the console
    and its worker processes): a figure the host's other load does not inflate."""
    tck = os.sysconf("SC_CLK_TCK")
    parent, cpu = {}, {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                st = Path(f"/proc/{d}/stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            parent[int(d)], cpu[int(d)] = int(st[1]), (int(st[11]) + int(st[12])) / tck
    total = 0.0
    for pid, c in cpu.items():
        q = pid
        while q and q != root_pid:
            q = parent.get(q, 0)
        total += c if q == root_pid else 0.0
    return total


def concurrency(latency_s: float, n: int, scenes: Path, data: Path) -> dict:
    sys.path.insert(0, str(ROOT / "tests" / "pipeline" / "localize"))
    from tests.pipeline.localize.emulators import emulator_process
    from pipeline.bench.localizers import gt_pixel
    from pipeline.task import load_task
    sid = "demo-sample"
    dot = gt_pixel(load_task(scenes / sid))
    with emulator_process("GeminiEmulator", api_key="bench-key", delay_s=latency_s, dot=dot, scene_size=(640, 480)) as emu:
        port = free_port()
        env = {**os.environ, "AERMANI_SERVE_TOKEN": TOKEN, "GEMINI_API_KEY": "bench-key", "AERMANI_GEMINI_BASE_URL": emu.url,
               "AERMANI_GEMINI_MAX_CONCURRENCY": str(max(4, n))}
        log = open(data / "serve.log", "wb")
        p = subprocess.Popen([sys.executable, "-m", "cli", "serve", "--port", str(port), "--data", str(data / "srv"),
                              "--scenes", str(scenes), "--no-view3d"], cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
        try:
            t_end = time.monotonic() + 60
            while b"Ctrl-C stops" not in (data / "serve.log").read_bytes():
                assert p.poll() is None and time.monotonic() < t_end, (data / "serve.log").read_text()
                time.sleep(0.1)
            base = f"http://127.0.0.1:{port}"
            one, _ = asyncio.run(_concurrent(base, 1, sid))
            c0 = tree_cpu_s(p.pid)
            many, gets = asyncio.run(_concurrent(base, n, sid))
            cpu_ms = (tree_cpu_s(p.pid) - c0) * 1e3 / n
        finally:
            p.terminate()
            p.wait(20)
            log.close()
    return {"one_s": one, "many_s": many, "gets_ms": gets, "cpu_ms_per_job": cpu_ms}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=30)
    ap.add_argument("--latency-s", type=float, default=2.0)
    ap.add_argument("--jobs", type=int, default=20)
    ap.add_argument("--skip-concurrency", action="store_true")
    args = ap.parse_args()
    from server.demo import ensure_demo_library
    tmp = Path(tempfile.mkdtemp(prefix="aermani-bench-console-"))
    try:
        scenes = tmp / "scenes"
        print("generating the demo scene library ...", flush=True)
        ensure_demo_library(scenes)
        print(f"host reference workload: {host_reference_ms():.1f} ms (lower = faster host right now)")
        r = in_process(args.runs, scenes, tmp / "data")
        ov, cr = r["override_ms"], r["create_click_ms"]
        print(f"override -> revision stored (1280x720, in-process, n={len(ov)}): p50 {pct(ov, 50):.1f} ms, "
              f"p90 {pct(ov, 90):.1f} ms   [target p50 <= 200 ms]")
        print(f"create (click) -> awaiting_confirmation (n={len(cr)}): p50 {pct(cr, 50):.1f} ms, p90 {pct(cr, 90):.1f} ms   "
              f"[target p50 <= 300 ms]")
        if not args.skip_concurrency:
            c = concurrency(args.latency_s, args.jobs, scenes, tmp)
            g = c["gets_ms"]
            print(f"{args.jobs} concurrent model jobs ({args.latency_s:.0f} s emulator latency): {c['many_s']:.2f} s vs one job "
                  f"{c['one_s']:.2f} s (ratio {c['many_s'] / c['one_s']:.2f}; target well under 2)")
            print(f"GET /api/v1/jobs/{{id}} meanwhile (n={len(g)}): p50 {pct(g, 50):.1f} ms, p99 {pct(g, 99):.1f} ms, "
                  f"max {max(g):.1f} ms   [target p99 <= 50 ms]")
            print(f"console CPU per model job (server + its workers, user+system): {c['cpu_ms_per_job']:.0f} ms; "
                  f"load average {os.getloadavg()[0]:.2f} (other work on the host slows the figures above)")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
