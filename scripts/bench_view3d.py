"""How long from `View3D.show_plan()` to the plan being drawn in a browser tab at 1280x720.

Headless Chromium (Debian's, SwiftShader: WebGL on the CPU, so slower than any GPU) shows the
sample scene; each round clears the plan, waits until its colour is gone, then calls show_plan()
and a requestAnimationFrame watcher in the page reads the canvas every frame until the descent's
colour is on it. Latency = the page's wall clock at that frame - the wall clock before the call
(same machine, so the same clock). Also prints the server-side show_plan() call time.

    .venv/bin/python scripts/bench_view3d.py [--rounds 20] [--width 1280 --height 720]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pipeline.bench.sample import make_sample_task  # noqa: E402
from pipeline.place import place_task  # noqa: E402
from server.view3d import COLOURS, PlanView, View3D  # noqa: E402
from tests.e2e.browser import (canvas_rgb, dismiss_viser_notifications, launch_chromium, new_page,  # noqa: E402
                               wait_for_viser)

# count canvas pixels near a colour, every animation frame, until `min` of them: then record the time
# Count pixels near a colour in a small box of the canvas (around where the plan's descent is drawn,
# found once per plan): cheap enough to run every frame without slowing the page it measures (a
# full-canvas read costs about a frame under software WebGL).
COUNT_JS = """() => { window.__countBox = ([rgb, tol, x, y, r]) => {
  const c = [...document.querySelectorAll('canvas')].sort((a, b) => b.width * b.height - a.width * a.height)[0];
  const w = 2 * r + 1;
  if (!window.__off) { window.__off = document.createElement('canvas'); }
  const off = window.__off; off.width = w; off.height = w;
  const ctx = off.getContext('2d', {willReadFrequently: true});
  ctx.clearRect(0, 0, w, w); ctx.drawImage(c, x - r, y - r, w, w, 0, 0, w, w);
  const d = ctx.getImageData(0, 0, w, w).data;
  let n = 0;
  for (let i = 0; i < d.length; i += 4)
    if (Math.abs(d[i] - rgb[0]) <= tol && Math.abs(d[i + 1] - rgb[1]) <= tol && Math.abs(d[i + 2] - rgb[2]) <= tol) n++;
  return n;
}; }"""

WATCH = """([rgb, tol, x, y, r, min]) => {
  window.__seen = null; window.__frames = [];
  const tick = () => {
    const now = performance.timeOrigin + performance.now();
    window.__frames.push(now);
    const n = window.__countBox([rgb, tol, x, y, r]);
    if (n >= min) { window.__seen = {t_ms: performance.timeOrigin + performance.now(), n}; return; }
    requestAnimationFrame(tick);
  };
  requestAnimationFrame(tick);
}"""


# the descent's colour as this renderer draws it (lines are shaded a little), its tolerance, the box's half-size
DESCENT_RGB, TOL, BOX_R = list(COLOURS["descent"]), 40, 6

FRAME_JS = """() => new Promise((res) => {
  const t = []; window.__viserMutable.requestRender();
  const f = () => { t.push(performance.now()); if (t.length < 12) requestAnimationFrame(f);
    else { const d = t.slice(1).map((x, i) => x - t[i]).sort((a, b) => a - b); res(d[d.length >> 1]); } };
  requestAnimationFrame(f); })"""


def _count(page, x: int, y: int) -> int:
    return page.evaluate("(a) => window.__countBox(a)", [DESCENT_RGB, TOL, x, y, BOX_R])


def _descent_boxes(view, page, results) -> tuple[list[tuple[int, int]], list[int]]:
    """Where each plan's descent is drawn (its pixels' median, once) and how many of its pixels lie there."""
    boxes, full = [], []
    for res in results:
        view.show_plan(PlanView.from_result("bench", 0, res))
        page.wait_for_timeout(3000)
        img = canvas_rgb(page).astype(int)
        vv, uu = np.nonzero(np.abs(img - DESCENT_RGB).max(axis=-1) <= TOL)
        assert len(uu) > 20, "the descent is not on the canvas"
        i = np.argsort(vv)[len(vv) // 2]
        x, y = int(uu[i]), int(vv[i])
        boxes.append((x, y))
        full.append(_count(page, x, y))
    return boxes, full


def _rounds(view, page, results, boxes, need: int, rounds: int) -> tuple[list[float], list[float]]:
    """Each round: clear the plan, then show the other one and time until its descent is drawn.
    Returns the latencies and the show_plan() call times, ms."""
    lat, call = [], []
    for i in range(rounds):
        k = i % 2
        x, y = round(boxes[k][0]), round(boxes[k][1])
        view.show_plan(None)
        t_end = time.time() + 10
        while _count(page, x, y) >= need and time.time() < t_end:
            time.sleep(0.02)
        page.evaluate(WATCH, [DESCENT_RGB, TOL, x, y, BOX_R, need])
        t0 = time.time() * 1e3
        view.show_plan(PlanView.from_result("bench", i + 1, results[k]))
        call.append(time.time() * 1e3 - t0)
        try:
            page.wait_for_function("() => window.__seen !== null", timeout=30_000)
        except Exception:
            print("not seen; box count now", _count(page, x, y), "frames", len(page.evaluate("() => window.__frames")),
                  view.state()["nodes"]["/plan/trajectory/descent"])
            page.screenshot(path="/tmp/bench_fail.png")
            raise
        seen = page.evaluate("() => window.__seen")
        frames = np.diff(page.evaluate("() => window.__frames"))
        lat.append(seen["t_ms"] - t0)
        print(f"round {i:2d}: drawn after {lat[-1]:7.1f} ms ({len(frames) + 1} frames watched, median interval "
              f"{np.median(frames) if len(frames) else float('nan'):.0f} ms; show_plan call {call[-1]:5.1f} ms; "
              f"{seen['n']} descent pixels in the box)", flush=True)
    return lat, call


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=20)
    ap.add_argument("--width", type=int, default=1280)
    ap.add_argument("--height", type=int, default=720)
    ap.add_argument("--max-points", type=int, default=150_000, help="View3D(max_scene_points=...)")
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    task = make_sample_task(args.width, args.height)
    # two plans to alternate (a new revision each round): the bin's rim and its centre
    f = task.scene
    from pipeline.geometry import project_world
    uv, _ = project_world(np.array([[1.70, 0.28, 0.81], [1.55, 0.28, 0.76]]), f.intrinsics, f.T_world_cam)
    results = [place_task(task, pixel=tuple(p)) for p in uv]
    assert all(r.ok for r in results), [r.message for r in results]
    view = View3D(max_scene_points=args.max_points)
    view.show_scene("bench", f, results[0].scene_model)
    view.show_plan(PlanView.from_result("bench", 0, results[0]))
    n_points = view.state()["n_scene_points"]
    with sync_playwright() as pw:
        browser = launch_chromium(pw)
        page, errors = new_page(browser, args.width, args.height)
        page.goto(view.url())
        wait_for_viser(page, ("/scene/cloud", "/plan/trajectory/descent"))
        dismiss_viser_notifications(page)
        page.wait_for_timeout(1000)
        page.evaluate(COUNT_JS)
        boxes, full = _descent_boxes(view, page, results)
        print("descent boxes", np.round(boxes, 1).tolist(), "descent pixels in them", full, flush=True)
        lat, call = _rounds(view, page, results, boxes, max(4, min(full) // 2), args.rounds)
        frame_ms = page.evaluate(FRAME_JS)   # what one frame costs this renderer while viser renders
        errors.assert_none()
        browser.close()
    view.stop()
    lat_a, call_a = np.array(lat), np.array(call)
    print(f"\nscene cloud: {n_points} points")
    print(f"show_plan() -> plan drawn in the browser ({args.width}x{args.height}, Chromium "
          f"SwiftShader, {args.rounds} rounds): p50 {np.percentile(lat_a, 50):.0f} ms, "
          f"p90 {np.percentile(lat_a, 90):.0f} ms, max {lat_a.max():.0f} ms")
    print(f"one animation frame while viser renders (this renderer, this machine): median {frame_ms:.0f} ms")
    print(f"show_plan() call itself (server side): p50 {np.percentile(call_a, 50):.1f} ms, "
          f"p90 {np.percentile(call_a, 90):.1f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
