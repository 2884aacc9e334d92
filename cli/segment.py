"""`aermani-place segment`: the held object's mask from its RGB-D view and a click, a box or its name."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .args import floats, key_values


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("segment", help="segment the held object in a task's object view (click, box or name)",
                       description="Segment the held object in TASK_DIR's object view and write its mask.")
    p.add_argument("task_dir", type=Path)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--click", action="append", metavar="U,V", help="a pixel on the object (repeat for several)")
    src.add_argument("--box", metavar="X0,Y0,X1,Y1", help="a box around the object, in pixels")
    src.add_argument("--text", metavar="NAME", help="the object's name (sam, sam-http)")
    p.add_argument("--backend", default=None, help="segmenter: tabletop (default, $AERMANI_SEGMENTER), sam-http, sam")
    p.add_argument("--config", action="append", default=[], metavar="KEY=VALUE", help="segmenter keyword argument")
    p.add_argument("--out", type=Path, help="write the mask here (8-bit PNG, 255 = object)")
    p.add_argument("--overlay", type=Path, help="write a picture of the mask over the object view here")
    p.add_argument("--save", action="store_true", help="store the mask in the task (object_mask.png + task.json)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_segment)


def _fail(msg: str, as_json: bool, status: str, code: int) -> int:
    if as_json:
        print(json.dumps({"status": status, "message": msg}))
    else:
        print(f"error ({status}): {msg}", file=sys.stderr)
    return code


def _segment(args) -> int:
    import os

    import cv2
    import numpy as np

    from pipeline.errors import AermaniError
    from pipeline.segment import SegmentPrompt, draw_prompt, get_segmenter, mask_overlay
    from pipeline.task import TASK_FILE, load_frame, read_task_doc, write_color

    backend = args.backend or os.environ.get("AERMANI_SEGMENTER") or "tabletop"
    try:
        prompt = SegmentPrompt(points=[tuple(floats(c, 2, "click")) for c in args.click or []],
                               box=tuple(floats(args.box, 4, "box")) if args.box else None, text=args.text)
        root = args.task_dir
        frame = load_frame(root, "object")
        seg = get_segmenter(backend, **key_values(args.config))
        import asyncio
        res = asyncio.run(seg.segment(frame, prompt))
    except AermaniError as e:
        return _fail(str(e), args.json, str(e.status), 2)
    out = res.to_json()
    out["prompt"] = prompt.to_json()
    out["task_dir"] = str(args.task_dir)
    if res.ok:
        m8 = res.mask.astype(np.uint8) * 255
        if args.out:
            cv2.imwrite(str(args.out), m8)
            out["out"] = str(args.out)
        if args.overlay:
            write_color(args.overlay, draw_prompt(mask_overlay(frame.color, res.mask), prompt))
            out["overlay"] = str(args.overlay)
        if args.save:
            cv2.imwrite(str(root / "object_mask.png"), m8)
            doc = read_task_doc(root)
            doc["object"]["mask"] = "object_mask.png"
            doc["object"]["mask_source"] = {"segmenter": backend, "prompt": prompt.to_json(), "from": "cli",
                                            "score": out["score"]}
            (root / TASK_FILE).write_text(json.dumps(doc, indent=1))
            out["saved"] = str(root / "object_mask.png")
    if args.json:
        print(json.dumps(out))
    else:
        print(f"status: {out['status']}  ({out['message']})")
        if res.ok:
            print(f"mask: {out['mask_area_px']} px, bbox {out['mask_bbox']}, score {out['score']}"
                  + "".join(f"; wrote {out[k]}" for k in ("out", "overlay", "saved") if k in out))
        if out["timings_ms"]:
            print("timings (ms): " + ", ".join(f"{k} {v:.1f}" for k, v in out["timings_ms"].items()))
    return 0 if res.ok else 1
