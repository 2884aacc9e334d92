#!/usr/bin/env python3
"""A task planner's view of the console: place a demo scene end to end with aermani_client.

    python scripts/planner_client.py --url http://127.0.0.1:8000 --token TOKEN \
        [--scene demo-sample] [--localizer replay|click|nano-banana-pro] [--pixel u,v] [--yes]

create -> follow the job's events to the plan -> (with --yes) confirm the revision it saw ->
follow the flight -> done. Without --yes it prints the plan and stops (nothing flies).
Exit 0 when the job ends `done` (or planned, without --yes).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))   # run from a source tree too

from aermani_client import ApiProblem, Client  # noqa: E402


def show(ev) -> None:
    """Print the stages and flight phases as they happen."""
    d = ev.data
    if ev.kind == "stage" and d.get("state") in ("done", "failed"):
        print(f"  stage {d['stage']:9s} {d['state']:6s} {d.get('ms', 0):8.1f} ms")
    elif ev.kind == "vehicle" and d.get("kind") == "phase":
        print(f"  flight phase: {d['phase']}")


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
    config = {"pixel": [float(x) for x in args.pixel.split(",")]} if args.pixel else {}
    with Client(args.url, token=args.token) as c:
        try:
            job = c.create_job(args.scene, args.instruction, args.localizer, config)
            print(f"job {job.id} created ({job.state}): {job.instruction!r} on {args.scene} via {args.localizer}")
            if job.state == "created":
                print("  (Click localizer without --pixel: waiting for a click; give --pixel u,v)")
                return 1
            job = c.wait_for(job.id, "awaiting_confirmation", args.timeout, on_event=show)
            if job.state != "awaiting_confirmation":
                print(f"planner: no flyable plan: {job.status}: {job.message}", file=sys.stderr)
                return 1
            res = job.result or {}
            print(f"plan revision {job.revision}: P* {res['p_star_world']}, release at {res['release_p_world']}, "
                  f"{res['plan']['duration_s']} s")
            if not args.yes:
                print("not confirmed (--yes to fly): nothing was sent to the vehicle")
                return 0
            c.confirm(job.id, job.revision)
            job = c.wait_for(job.id, "done", args.timeout, on_event=show)
        except ApiProblem as e:
            print(f"planner: refused ({e.status} {e.type}): {e.detail}", file=sys.stderr)
            return 1
    ex = job.execution.model_dump(mode="json") if job.execution is not None else {}
    out = ex.get("result") or {}
    print(f"job {job.id}: {job.state}: {job.message}")
    if out.get("release_error_m") is not None:
        print(f"  release error {out['release_error_m'] * 100:.1f} cm; setpoints {out['setpoint_rate_hz']} Hz")
    oc = ex.get("outcome") or {}
    if oc.get("rest_p_world"):
        print(f"  object came to rest at {oc['rest_p_world']} ({oc['rest_error_m'] * 100:.1f} cm from P*, simulated drop)")
    print(json.dumps({"job_id": job.id, "state": str(job.state), "release_error_m": out.get("release_error_m")}))
    return 0 if job.state == "done" else 1


if __name__ == "__main__":
    sys.exit(main())
