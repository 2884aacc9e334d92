"""`aermani-place place` and `aermani-place sample-task`."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .args import floats


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("place", help="run the placement pipeline on a task directory",
                       description="Localize (pixel or edited image), ground, align, refine and plan a top-down placement.")
    p.add_argument("task_dir", type=Path)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--pixel", help="U,V pixel on the scene image (User-Click path)")
    src.add_argument("--edited", type=Path, help="edited image with the neon-green marker (marker path)")
    p.add_argument("--start", help="X,Y,Z gripper position at t=0 in world metres (default 0,0,2)")
    p.add_argument("--json", action="store_true", help="print one JSON object (the PLAN.json the executor takes)")
    p.add_argument("--out", type=Path, help="also write the JSON to this file")
    p.set_defaults(func=_place)

    s = sub.add_parser("sample-task", help="write a small generated task (table, bin, tray, an object)")
    s.add_argument("out_dir", type=Path)
    s.add_argument("--width", type=int, default=640)
    s.add_argument("--height", type=int, default=480)
    s.add_argument("--edited-example", action="store_true",
                   help="also write edited_example.png: the scene with a drawn dot at the ground truth (a stand-in "
                        "for a model's edit, to try the marker path)")
    s.set_defaults(func=_sample_task)


def _fail(msg: str, as_json: bool, status: str = "invalid_input") -> int:
    if as_json:
        print(json.dumps({"status": status, "message": msg, "trajectory": []}))
    else:
        print(f"error: {msg}", file=sys.stderr)
    return 2


def _place(args) -> int:
    from pipeline.errors import AermaniError
    from pipeline.place import place_task
    from pipeline.task import load_task, read_color

    pixel = floats(args.pixel, 2, "pixel") if args.pixel else None
    start = floats(args.start, 3, "start") if args.start else None
    try:
        task = load_task(args.task_dir)
        edited = read_color(args.edited, "edited") if args.edited else None
        res = place_task(task, pixel=pixel, edited=edited, start_p_world=start)
    except AermaniError as e:
        return _fail(str(e), args.json, str(e.status))
    doc = res.to_json()
    doc["task_id"] = task.task_id
    doc["instruction"] = task.instruction
    if task.p_gt_world is not None and res.p_star_world is not None:
        import numpy as np
        doc["pe_cm"] = round(float(np.linalg.norm(res.p_star_world - task.p_gt_world) * 100), 3)
    text = json.dumps(doc)
    if args.out:
        args.out.write_text(text)
    if args.json:
        print(text)
    else:
        print(f"status: {doc['status']}  ({doc['message']})")
        print(f"pixel: {doc['pixel']}  P_init: {doc['p_init_world']}  P*: {doc['p_star_world']}")
        if "pe_cm" in doc:
            print(f"placement error vs ground truth: {doc['pe_cm']:.2f} cm")
        if doc["trajectory"]:
            print(f"trajectory: {len(doc['trajectory'])} samples, {doc['plan']['duration_s']} s, release at "
                  f"t={doc['t_release_s']} s, {doc['release_p_world']}")
        print("timings (ms): " + ", ".join(f"{k} {v:.1f}" for k, v in doc["timings_ms"].items()))
    return 0 if res.ok else 1


def _sample_task(args) -> int:
    import cv2
    import numpy as np

    from pipeline.bench.sample import make_sample_task
    from pipeline.geometry import project_world
    from pipeline.task import save_task, write_color

    task = make_sample_task(args.width, args.height)
    save_task(task, args.out_dir)
    uv, _ = project_world(task.p_gt_world, task.scene.intrinsics, task.scene.T_world_cam)
    u, v = (float(x) for x in uv[0])
    print(f"wrote {args.out_dir}: \"{task.instruction}\"; ground-truth pixel {u:.1f},{v:.1f}")
    if args.edited_example:
        img = task.scene.color.copy()
        cv2.circle(img, (int(round(u)), int(round(v))), max(3, args.width // 100), (57, 255, 20), -1, cv2.LINE_AA)
        write_color(Path(args.out_dir) / "edited_example.png", img)
        print(f"wrote {args.out_dir / 'edited_example.png'}")
    return 0
