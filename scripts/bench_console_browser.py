#!/usr/bin/env python3
"""Click on the scene image -> the new plan drawn, measured in the browser (issue target: p50
<= 500 ms at 1280x720, page and 3D view).

    python scripts/bench_console_browser.py [--runs 20] [--no-view3d]

Starts `aermani-place serve --demo`, opens the page in Debian's headless Chromium (Playwright),
opens a Click-mode job on the 1280x720 demo scene and clicks the scene image `--runs` times at
slightly different points. For each click it records, in the page's clock (performance.now()):
  page:  the click event -> the plan panel showing the new revision (the page's redraw done);
  3D:    the click event -> the 3D view's canvas pixels changing in the viser iframe (the new
         trajectory drawn), sampled every animation frame inside the iframe.
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
TOKEN = "bench-browser-token-0123"

WATCH_PAGE = """(rev) => { window.__aermani_t = null; new Promise((resolve) => {
  const el = document.querySelector('[data-testid="plan-revision"]');
  const t0 = performance.now();
  const check = () => {
    const e = document.querySelector('[data-testid="plan-revision"]');
    if (e && e.textContent === String(rev)) { resolve(performance.now()); return true; }
    return false;
  };
  if (check()) return;
  const mo = new MutationObserver(() => { if (check()) mo.disconnect(); });
  mo.observe(document.getElementById('plan'), { childList: true, subtree: true, characterData: true });
  setTimeout(() => { mo.disconnect(); resolve(-1); }, 10000);
  void el; void t0;
}).then((t) => { window.__aermani_t = t; }, () => { window.__aermani_t = -3; }); }"""

# inside the viser iframe: resolve with the time (page clock via performance.timeOrigin) when
# the WebGL canvas's pixels change from what they are now
WATCH_3D = """() => { window.__aermani_t = null; new Promise((resolve) => {
  const cs = [...document.querySelectorAll('canvas')];   // viser also has a 0x0 helper canvas
  cs.sort((a, b) => b.width * b.height - a.width * a.height);
  const c = cs[0];
  if (!c || !c.width) { resolve(-2); return; }
  const gl = c.getContext('webgl2') || c.getContext('webgl');
  const grab = () => { const t = document.createElement('canvas'); t.width = 96; t.height = 64;
    const g = t.getContext('2d'); g.drawImage(c, 0, 0, 96, 64); return g.getImageData(0, 0, 96, 64).data; };
  const base = grab();
  const t_end = performance.now() + 10000;
  const step = () => {
    const now = grab();
    let diff = 0;
    for (let i = 0; i < now.length; i += 4) diff += Math.abs(now[i] - base[i]) + Math.abs(now[i + 1] - base[i + 1]);
    if (diff > 2000) { resolve(performance.timeOrigin + performance.now()); return; }
    if (performance.now() > t_end) { resolve(-1); return; }
    requestAnimationFrame(step);
  };
  requestAnimationFrame(step);
  void gl;
}).then((t) => { window.__aermani_t = t; }, () => { window.__aermani_t = -3; }); }"""


def _serve(tmp: Path, no_view3d: bool) -> tuple[subprocess.Popen, int]:
    """`serve --demo` on a free port with its data under tmp, once it says it is ready."""
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    log = tmp / "serve.log"
    cmd = [sys.executable, "-m", "cli", "serve", "--demo", "--port", str(port), "--data", str(tmp / "data")]
    if no_view3d:
        cmd.append("--no-view3d")
    proc = subprocess.Popen(cmd, cwd=ROOT, env={**os.environ, "AERMANI_SERVE_TOKEN": TOKEN}, stdout=open(log, "wb"),
                            stderr=subprocess.STDOUT)
    try:
        while "Ctrl-C stops" not in log.read_text(errors="replace"):
            if proc.poll() is not None:
                raise SystemExit(f"serve exited:\n{log.read_text()[-2000:]}")
            time.sleep(0.2)
    except BaseException:   # Ctrl-C while it starts: it goes too
        proc.terminate()
        raise
    return proc, port


def _clicks(page, img, view, uv0, runs: int) -> tuple[list[float], list[float]]:
    """Click near uv0 runs+1 times (the first only warms up); ms from each click until the page
    (and the 3D view, when there is one) drew the new plan."""
    u0, v0 = uv0
    page_ms, view_ms = [], []
    for i in range(runs + 1):
        box = img.bounding_box()
        du, dv = (i % 5 - 2) * 6, (i % 3 - 1) * 6
        x, y = (u0 + du) / 1280 * box["width"], (v0 + dv) / 720 * box["height"]
        page.evaluate(WATCH_PAGE, i + 1)          # the revision this click makes
        w_3d = view is not None and i > 0
        if w_3d:
            view.evaluate(WATCH_3D)
        t_click = page.evaluate("performance.timeOrigin + performance.now()")
        img.click(position={"x": x, "y": y})
        page.wait_for_function("window.__aermani_t !== null", timeout=15000)
        t_page = page.evaluate("window.__aermani_t")
        if os.environ.get("BENCH_DEBUG"):
            print("click", i, "rev", i + 1, "t_page", t_page, "t_click", t_click, file=sys.stderr)
        origin = page.evaluate("performance.timeOrigin")
        if i == 0:
            page.wait_for_timeout(1500)   # the first plan also draws the scene in 3D
            continue
        if t_page > 0:
            page_ms.append(origin + t_page - t_click)
        if w_3d:
            view.wait_for_function("window.__aermani_t !== null", timeout=15000)
            t3 = view.evaluate("window.__aermani_t")
            if os.environ.get("BENCH_DEBUG"):
                print("  3d", t3 - t_click if t3 > 0 else t3, file=sys.stderr)
            if t3 > 0:
                view_ms.append(t3 - t_click)
        page.wait_for_timeout(300)
    return page_ms, view_ms


def _report(page_ms: list[float], view_ms: list[float], no_view3d: bool) -> None:
    p = np.asarray(page_ms)
    print(f"click -> new plan drawn in the page (1280x720, n={len(p)}): p50 {np.percentile(p, 50):.0f} ms, "
          f"p90 {np.percentile(p, 90):.0f} ms   [target p50 <= 500 ms]")
    if view_ms:
        v = np.asarray(view_ms)
        print(f"click -> new plan drawn in the 3D view (n={len(v)}): p50 {np.percentile(v, 50):.0f} ms, "
              f"p90 {np.percentile(v, 90):.0f} ms   [target p50 <= 500 ms]")
    elif not no_view3d:
        print("3D view: no canvas change detected (no WebGL, or viser not connected)")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--no-view3d", action="store_true")
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    from pipeline.bench.localizers import gt_pixel
    from pipeline.task import load_task
    from server.demo import ensure_demo_library
    tmp = Path(tempfile.mkdtemp(prefix="aermani-bench-browser-"))
    ensure_demo_library(tmp / "data" / "scenes")
    proc, port = _serve(tmp, args.no_view3d)
    try:
        sid = "demo-direct-surface"
        uv0 = gt_pixel(load_task(tmp / "data" / "scenes" / sid))
        chromium = shutil.which("chromium") or "/usr/bin/chromium"
        flags = ["--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
        with sync_playwright() as pw:
            b = pw.chromium.launch(executable_path=chromium, args=flags)
            page = b.new_page(viewport={"width": 1560, "height": 1100})
            page.goto(f"http://127.0.0.1:{port}/#token={TOKEN}")
            page.get_by_role("combobox", name="Scene", exact=True).select_option(sid)
            page.get_by_role("combobox", name="Localizer", exact=True).select_option("click")
            img = page.get_by_role("img", name="Scene image")
            img.wait_for()
            page.wait_for_function(f"document.getElementById('scene-img').dataset.loadedScene === '{sid}'")
            view = None
            if not args.no_view3d:
                page.wait_for_timeout(4000)   # viser connects and draws the scene
                view = next((f for f in page.frames if f != page.main_frame), None)
            page_ms, view_ms = _clicks(page, img, view, uv0, args.runs)
            b.close()
    finally:
        proc.terminate()
        proc.wait(20)
        shutil.rmtree(tmp, ignore_errors=True)
    _report(page_ms, view_ms, args.no_view3d)
    return 0


if __name__ == "__main__":
    sys.exit(main())
