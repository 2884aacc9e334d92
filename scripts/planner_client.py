#!/usr/bin/env python3
"""A task planner's view of the console API: place a demo scene end to end.

    python scripts/planner_client.py --url http://127.0.0.1:8000 --token TOKEN \
        [--scene demo-sample] [--localizer replay|click|nano-banana-pro] [--yes]

create (202) -> follow the job's SSE events -> plan ready (awaiting_confirmation) -> confirm the
revision it saw -> follow the flight -> done. Without --yes it prints the plan and stops before
confirming (nothing flies). Exit 0 when the job ends `done` (or planned, without --yes).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import httpx


def events(client: httpx.Client, job_id: str, timeout_s: float):
    """Yield (event, data) from the job's SSE stream until it ends."""
    with client.stream("GET", f"/api/v1/jobs/{job_id}/events", timeout=httpx.Timeout(timeout_s, read=timeout_s)) as r:
        r.raise_for_status()
        ev, data = "message", []
        for line in r.iter_lines():
            if line.startswith("event:"):
                ev = line[6:].strip()
            elif line.startswith("data:"):
                data.append(line[5:].strip())
            elif line == "":
                if data:
                    yield ev, json.loads("\n".join(data))
                ev, data = "message", []


def wait_for(client: httpx.Client, job_id: str, states: set[str], timeout_s: float) -> dict:
    """Follow the stream until the job is in one of `states` (the stream carries the whole job)."""
    t_end = time.monotonic() + timeout_s
    for ev, data in events(client, job_id, timeout_s):
        job = data.get("job", data) if ev in ("snapshot", "state") else None
        if ev == "stage" and data.get("state") in ("done", "failed"):
            print(f"  stage {data['stage']:9s} {data['state']:6s} {data.get('ms', 0):8.1f} ms")
        elif ev == "vehicle" and data.get("kind") == "phase":
            print(f"  flight phase: {data['phase']}")
        if job is not None and job.get("state") in states:
            return job
        if time.monotonic() > t_end:
            break
    job = client.get(f"/api/v1/jobs/{job_id}").json()
    if job["state"] in states:
        return job
    raise TimeoutError(f"job {job_id} is {job['state']}, not {sorted(states)}, after {timeout_s:.0f} s")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--url", default="http://127.0.0.1:8000")
    ap.add_argument("--token", default=os.environ.get("AERMANI_SERVE_TOKEN"), help="bearer token (or AERMANI_SERVE_TOKEN)")
    ap.add_argument("--scene", default="demo-sample")
    ap.add_argument("--instruction", default=None)
    ap.add_argument("--localizer", default="replay")
    ap.add_argument("--pixel", default=None, help="u,v for --localizer click")
    ap.add_argument("--yes", action="store_true", help="confirm and fly the plan")
    ap.add_argument("--timeout", type=float, default=120.0)
    args = ap.parse_args(argv)
    if not args.token:
        print("planner: give --token (printed by `aermani-place serve`) or set AERMANI_SERVE_TOKEN", file=sys.stderr)
        return 2
    client = httpx.Client(base_url=args.url, headers={"Authorization": f"Bearer {args.token}"}, timeout=30)
    config = {}
    if args.pixel:
        config["pixel"] = [float(x) for x in args.pixel.split(",")]
    body = {"scene_id": args.scene, "instruction": args.instruction, "localizer": {"name": args.localizer, "config": config}}
    r = client.post("/api/v1/jobs", json=body, headers={"Idempotency-Key": f"planner-{args.scene}-{time.time_ns()}"})
    if r.status_code >= 400:
        print(f"planner: create refused ({r.status_code}): {r.json().get('detail')}", file=sys.stderr)
        return 1
    job = r.json()
    print(f"job {job['id']} created ({job['state']}): {job['instruction']!r} on {args.scene} via {args.localizer}")
    if job["state"] == "created":
        print("  (Click localizer without --pixel: waiting for a click; give --pixel u,v)")
        return 1
    job = wait_for(client, job["id"], {"awaiting_confirmation", "failed", "aborted"}, args.timeout)
    if job["state"] != "awaiting_confirmation":
        print(f"planner: no flyable plan: {job['status']}: {job['message']}", file=sys.stderr)
        return 1
    res = job["result"]
    print(f"plan revision {job['revision']}: P* {res['p_star_world']}, release at {res['release_p_world']}, "
          f"{res['plan']['duration_s']} s")
    if not args.yes:
        print("not confirmed (--yes to fly): nothing was sent to the vehicle")
        return 0
    r = client.post(f"/api/v1/jobs/{job['id']}/confirm", json={"plan_revision": job["revision"]})
    if r.status_code >= 400:
        print(f"planner: confirm refused ({r.status_code}): {r.json().get('detail')}", file=sys.stderr)
        return 1
    job = wait_for(client, job["id"], {"done", "failed", "aborted", "interrupted"}, args.timeout)
    ex = job.get("execution") or {}
    out = ex.get("result") or {}
    print(f"job {job['id']}: {job['state']}: {job['message']}")
    if out.get("release_error_m") is not None:
        print(f"  release error {out['release_error_m'] * 100:.1f} cm; setpoints {out['setpoint_rate_hz']} Hz")
    oc = ex.get("outcome") or {}
    if oc.get("rest_p_world"):
        print(f"  object came to rest at {oc['rest_p_world']} ({oc['rest_error_m'] * 100:.1f} cm from P*, simulated drop)")
    print(json.dumps({"job_id": job["id"], "state": job["state"], "release_error_m": out.get("release_error_m")}))
    return 0 if job["state"] == "done" else 1


if __name__ == "__main__":
    sys.exit(main())
