#!/usr/bin/env python
"""How long do N concurrent localize() calls take compared with one? (no backend may block the loop)

Runs a backend against its wire-format emulator (tests/pipeline/localize/emulators.py) in a
separate process, with an artificial provider latency, and prints one call vs N concurrent calls.

    python scripts/bench_concurrency.py                      # gemini, 10 concurrent, 2 s latency
    python scripts/bench_concurrency.py --backend fal --latency-s 1 -n 10
"""
from __future__ import annotations

import argparse
import asyncio
import os
import statistics
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

EMULATORS = {"gemini": "GeminiEmulator", "openai": "OpenAIEmulator", "fal": "FalEmulator", "replicate": "ReplicateEmulator"}


async def run(backend: str, url: str, n: int, repeats: int) -> tuple[list[float], list[float]]:
    from pipeline.localize import get_localizer
    from tests.pipeline.localize.emulators import synthetic_scene
    scene = synthetic_scene(640, 480, seed=3)
    loc = get_localizer(backend, base_url=url, api_key="bench-key-0123456789", timeout_s=60, poll_interval_s=0.05,
                        max_concurrency=max(n, 1))
    r = await loc.localize(scene, "place the battery in the red bin")   # warm-up (imports, caches)
    assert r.ok, (r.status, r.message)
    ones, many = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        r = await loc.localize(scene, "place the battery in the red bin")
        ones.append(time.perf_counter() - t0)
        assert r.ok, (r.status, r.message)
        t0 = time.perf_counter()
        rs = await asyncio.gather(*(loc.localize(scene, "place the battery in the red bin") for _ in range(n)))
        many.append(time.perf_counter() - t0)
        assert all(x.ok for x in rs), [(x.status, x.message) for x in rs if not x.ok]
    return ones, many


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--backend", default="gemini", choices=sorted(EMULATORS))
    ap.add_argument("-n", type=int, default=10, help="concurrent calls")
    ap.add_argument("--latency-s", type=float, default=2.0, help="emulated provider latency per request")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    from tests.pipeline.localize.emulators import emulator_process
    with emulator_process(EMULATORS[args.backend], api_key="bench-key-0123456789", delay_s=args.latency_s) as emu:
        ones, many = asyncio.run(run(args.backend, emu.url, args.n, args.repeats))
    one, m = statistics.median(ones), statistics.median(many)
    print(f"backend={args.backend} latency_s={args.latency_s} cpus={os.cpu_count()} repeats={args.repeats}")
    print(f"1 call:            {one:6.2f} s  (median)")
    print(f"{args.n} concurrent calls: {m:6.2f} s  (median)  = {m / one:.2f}x one call; serial would be ~{args.n:.0f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
