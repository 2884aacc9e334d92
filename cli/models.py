"""`aermani-place models`: list the localizer backends, whether each is configured, and run a
one-image check on request. Keys are reported as set/unset, never printed."""
from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from pipeline.localize.catalog import DESCRIPTIONS, NEEDS_ARGS, describe  # noqa: F401 - re-exported


def _parse_sets(pairs: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for p in pairs or []:
        k, sep, v = p.partition("=")
        if not sep or not k:
            raise SystemExit(f"--set expects key=value, got {p!r}")
        try:
            out[k] = json.loads(v)
        except ValueError:
            out[k] = v
    return out


def demo_scene():
    """A plain synthetic table-top, for a check without an image of one's own."""
    import numpy as np
    h, w = 480, 640
    yy, xx = np.mgrid[0:h, 0:w]
    img = np.zeros((h, w, 3), np.uint8)
    img[...] = (150, 120, 95)
    img[: h // 3] = (200, 200, 205)                     # wall
    img[h // 3:, :, 0] = (140 + 30 * np.sin(xx[h // 3:] / 40.0)).astype(np.uint8)   # wood grain
    img[300:380, 420:540] = (180, 30, 30)               # a red bin
    img[320:360, 120:200] = (40, 60, 160)               # a blue box
    return img


def cmd_models(args: argparse.Namespace) -> int:
    from pipeline.localize import available_localizers
    names = available_localizers()
    if not args.check:
        rows = [describe(n) for n in names]
        if args.json:
            print(json.dumps(rows, indent=1))
            return 0
        print(f"{'backend':26} {'configured':10} {'model':38} key / endpoint")
        for r in rows:
            conf = {True: "yes", False: "no"}.get(r["configured"], str(r["configured"]))
            where = ""
            if r.get("key_env"):
                where = f"{r['key_env']} ({'set' if r.get('key_set') else 'unset'})"
            if r.get("base_url") and "127.0.0.1" in r["base_url"] or r["name"] in ("http", "molmo", "robopoint"):
                where = f"{r.get('base_url')}  " + where
            print(f"{r['name']:26} {conf:10} {str(r['model'] or '-'):38} {where}")
            if r.get("error"):
                print(f"{'':26} error: {r['error']}")
        print("\nrun a one-image check: aermani-place models --check NAME [--image scene.png] [--set model=...]")
        return 0
    return _check(args)


def _check(args: argparse.Namespace) -> int:
    import asyncio

    from pipeline.errors import AermaniError, STAGE_OF_STATUS
    from pipeline.localize import get_localizer
    if args.image:
        import cv2
        bgr = cv2.imread(args.image, cv2.IMREAD_COLOR)
        if bgr is None:
            print(f"cannot read image {args.image}", file=sys.stderr)
            return 2
        scene = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    else:
        scene = demo_scene()
    worst = 0
    for name in args.check:
        try:
            loc = get_localizer(name, **_parse_sets(args.set))
            res = asyncio.run(loc.localize(scene, args.instruction, **({"task_id": args.task_id} if args.task_id else {})))
        except AermaniError as e:
            print(json.dumps({"backend": name, "status": str(e.status), "message": str(e)}))
            worst = max(worst, 2)
            continue
        out = res.to_json()
        out["evidence"] = {k: v for k, v in out["evidence"].items() if k in ("provider_meta", "raw_answer", "detection")}
        print(json.dumps(out, indent=1, default=str))
        if args.save and res.evidence.get("edited_image") is not None:
            from pipeline.localize.editors.replay import save_replay
            print(f"saved {save_replay(res, args.save, name)}", file=sys.stderr)
        # the backend works if the call went through, whatever the model made of the scene
        if str(res.status).startswith("editor_") or STAGE_OF_STATUS.get(res.status) is None and not res.ok:
            worst = max(worst, 1)
    return worst


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("models", help="list localizer backends and check one",
                              description="List the localizer backends (image editors, pointing models), whether "
                                          "each is configured from the environment, and optionally run a one-image check.")
    p.add_argument("--json", action="store_true", help="machine-readable listing")
    p.add_argument("--check", nargs="+", metavar="NAME", help="run one localize() on a scene with these backends")
    p.add_argument("--image", help="scene image (PNG/JPEG); default: a synthetic table-top")
    p.add_argument("--instruction", default="place the object in the red bin")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="backend setting, e.g. model=gemini-2.5-flash-image")
    p.add_argument("--task-id", help="for the replay backend")
    p.add_argument("--save", metavar="DIR", help="save the edited image as a replay folder entry")
    p.set_defaults(func=cmd_models)
