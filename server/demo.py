"""The demo scene library `serve --demo` starts with: one generated task per benchmark category,
each with a stored edit (a neon dot drawn the way an editor returns it: at the editor's own
output size) so the marker path works offline through `replay`; the small sample task; and one
scene whose stored edit has no dot, to show a failed localization and its rescue by a click."""
from __future__ import annotations

import json
import logging
from pathlib import Path

import cv2
import numpy as np

log = logging.getLogger("aermani.console.demo")

DEMO_SEED = 7


def _edit_like_a_provider(color: np.ndarray, uv, with_dot: bool = True) -> np.ndarray:
    from pipeline.bench.editsim import _native, draw_dot
    h, w = color.shape[:2]
    img = draw_dot(color, uv, radius=max(4.0, w * 0.007)) if with_dot else color.copy()
    W, H = _native("gemini", w, h)   # editors answer at their own size and aspect
    return cv2.resize(img, (W, H), interpolation=cv2.INTER_AREA)


def _write(task, root: Path, label: str, note: str, with_dot: bool = True) -> None:
    from pipeline.geometry import project_world
    from pipeline.task import save_task, write_color
    d = save_task(task, root / task.task_id)
    uv, _ = project_world(task.p_gt_world, task.scene.intrinsics, task.scene.T_world_cam)
    write_color(d / "edited.png", _edit_like_a_provider(task.scene.color, uv[0], with_dot))
    (d / "console.json").write_text(json.dumps({"label": label, "note": note}))


def ensure_demo_library(root: str | Path) -> list[str]:
    """Write the demo scenes that are missing; returns the scene ids."""
    from dataclasses import replace

    from pipeline.bench.generate import CATEGORIES, generate_task
    from pipeline.bench.sample import make_sample_task
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    ids = []
    sample_id = "demo-sample"
    if not (root / sample_id / "task.json").is_file():
        t = make_sample_task(640, 480)
        _write(replace(t, task_id=sample_id), root, "Sample: battery into the red bin (640x480)",
               "the small sample task; stored edit from an editor at 1200x896")
    ids.append(sample_id)
    for i, cat in enumerate(CATEGORIES):
        sid = f"demo-{cat.replace('_', '-')}"
        if not (root / sid / "task.json").is_file():
            log.info("generating demo scene %s", sid)
            t = generate_task(i, DEMO_SEED, cat)
            _write(replace(t, task_id=sid), root, f"{cat.replace('_', ' ').capitalize()} (1280x720)",
                   "generated benchmark-style scene with a stored edit")
        ids.append(sid)
    sid = "demo-no-dot"
    if not (root / sid / "task.json").is_file():
        t = make_sample_task(640, 480)
        _write(replace(t, task_id=sid), root, "Failed edit: the model drew no dot",
               "the stored edit came back without a marker: replay fails with no_marker; click to rescue", with_dot=False)
    ids.append(sid)
    return ids
