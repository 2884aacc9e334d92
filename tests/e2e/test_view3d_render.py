"""The 3D view in real headless Chromium (Debian's, SwiftShader WebGL): the scene and the plan's
phase colours are on the canvas (pixels, not just a canvas element), a click on the canvas comes
back as the scene point under the cursor, and the "Collision geometry" checkbox works.
Screenshots: build/test-artifacts/view3d/."""
from __future__ import annotations

import contextlib
import threading
import time

import numpy as np
import pytest

from tests.e2e.browser import (ARTIFACTS, canvas_rgb, chromium_path, dismiss_viser_notifications, launch_chromium,
                               new_page, wait_for_node_shown, wait_for_viser)

pytest.importorskip("playwright")
if chromium_path() is None:
    pytest.skip("no chromium binary (scripts/system-deps.sh --test installs it)", allow_module_level=True)


from pipeline.bench.sample import make_sample_task  # noqa: E402
from pipeline.place import place_task  # noqa: E402
from server.view3d import COLOURS, PlanView, View3D  # noqa: E402

OUT = ARTIFACTS / "view3d"
RIM_PIXEL = (204.6, 192.0)   # refinement moves this point 4 cm into the red bin
PLAN_KEYS = ("p_init", "p_star", "transit", "descent", "release", "retract")


def _same_size(img: np.ndarray, like: np.ndarray) -> np.ndarray:
    if img.shape == like.shape:
        return img
    import cv2
    return cv2.resize(img, (like.shape[1], like.shape[0]), interpolation=cv2.INTER_NEAREST)


def classify_changed(with_plan: np.ndarray, without: np.ndarray) -> dict[str, int]:
    """Pixels that the plan changed, by nearest plan colour (lines are shaded a little, so exact
    matches are not expected; a changed pixel within 70 of a palette colour counts for it).

    viser lowers its canvas resolution when frames are slow (software WebGL on a loaded host), so
    the two grabs may differ in size: compare them at the first one's size."""
    without = _same_size(without, with_plan)
    changed = np.abs(with_plan.astype(np.int16) - without.astype(np.int16)).max(axis=-1) > 30
    px = with_plan[changed].astype(np.int16)
    pal = np.array([COLOURS[k] for k in PLAN_KEYS], np.int16)
    d = np.abs(px[:, None, :] - pal[None]).max(axis=-1)
    best = d.argmin(axis=1)
    ok = d[np.arange(len(px)), best] <= 70
    return {k: int(np.count_nonzero(ok & (best == i))) for i, k in enumerate(PLAN_KEYS)}


def project_to_screen(p_world, client_camera, width, height) -> tuple[float, float]:
    """Where the browser's camera (as it reports it to the server) draws p_world."""
    from viser import transforms as tf

    R = tf.SO3(np.asarray(client_camera.wxyz)).as_matrix()      # OpenCV camera axes in world
    p_cam = R.T @ (np.asarray(p_world) - np.asarray(client_camera.position))
    f = (height / 2) / np.tan(client_camera.fov / 2)
    return width / 2 + f * p_cam[0] / p_cam[2], height / 2 + f * p_cam[1] / p_cam[2]


def test_view3d_renders_scene_and_plan_and_clicks_come_back(playwright_instance):
    OUT.mkdir(parents=True, exist_ok=True)
    task = make_sample_task()
    res = place_task(task, pixel=RIM_PIXEL)
    assert res.ok
    view = View3D()
    clicks: list[np.ndarray] = []
    clicked = threading.Event()
    view.on_scene_click(lambda p: (clicks.append(p), clicked.set()))
    try:
        view.show_scene("sample", task.scene, res.scene_model)
        view.show_plan(PlanView.from_result("job-e2e", 1, res))
        # one Playwright per session (conftest's playwright_instance): two sync ones cannot nest
        with contextlib.nullcontext(playwright_instance) as pw:
            browser = launch_chromium(pw)
            print("chromium", browser.version)
            page, errors = new_page(browser, 1280, 720)
            page.goto(view.url())
            wait_for_viser(page, ("/scene/cloud", "/plan/trajectory/descent", "/plan/p_star"))
            dismiss_viser_notifications(page)
            page.wait_for_timeout(1500)
            with_plan = canvas_rgb(page)
            page.screenshot(path=str(OUT / "plan.png"))
            from PIL import Image
            Image.fromarray(with_plan).save(OUT / "plan_canvas.png")

            # the scene: most of the canvas drawn, in the scene image's own colours (flat-shaded
            # points keep them exactly); the table's colour is there in quantity
            bg = (with_plan.astype(int).sum(axis=-1) == 0)    # transparent canvas reads as black
            assert bg.mean() < 0.75, f"{bg.mean():.0%} of the canvas is empty"
            table_rgb = np.median(task.scene.color[290:310, 300:340].reshape(-1, 3), axis=0)
            near_table = np.abs(with_plan.astype(int) - table_rgb).max(axis=-1) <= 12
            assert near_table.mean() > 0.05, f"table colour {table_rgb} on {near_table.mean():.1%} of the canvas"

            # the plan: clear it, and every phase colour and marker goes away with it
            view.show_plan(None)
            wait_for_node_shown(page, "/plan/p_star", False)
            page.wait_for_timeout(1000)
            without = canvas_rgb(page)
            counts = classify_changed(with_plan, without)
            print("plan pixels by colour", counts)
            for k in ("transit", "descent", "retract"):
                assert counts[k] >= 100, (k, counts)
            for k in ("p_star", "release"):
                assert counts[k] >= 15, (k, counts)
            assert counts["p_init"] >= 15, counts        # marker + object cloud at X_init on the rim

            # a click on the canvas where P* is drawn comes back as the scene point there
            view.show_plan(PlanView.from_result("job-e2e", 1, res))
            wait_for_node_shown(page, "/plan/p_star", True)
            page.wait_for_timeout(1000)
            client = next(iter(view.server.get_clients().values()))
            u, v = project_to_screen(res.p_star_world, client.camera, 1280, 720)
            assert 0 < u < 1280 and 0 < v < 720
            page.mouse.click(u, v)
            assert clicked.wait(20), "no click reached the server"
            assert np.linalg.norm(clicks[0] - res.p_star_world) < 0.03, (clicks[0], res.p_star_world)
            assert view.state()["nodes"]["/click"]["shown"]

            # the GUI checkbox shows the collision geometry (and hides the cloud)
            page.get_by_label("Collision geometry").check()
            t0 = time.time()
            while not view.state()["collision_visible"] and time.time() - t0 < 10:
                time.sleep(0.1)
            st = view.state()
            assert st["collision_visible"] and st["nodes"]["/scene/collision"]["shown"]
            page.wait_for_timeout(2000)
            coll = canvas_rgb(page)
            page.screenshot(path=str(OUT / "collision.png"), timeout=120_000)   # ~20k instanced columns: slow on a CPU
            coll = _same_size(coll, with_plan)     # viser may have lowered its resolution meanwhile
            assert np.abs(coll.astype(int) - with_plan.astype(int)).max(axis=-1).__gt__(30).mean() > 0.1
            errors.assert_none()
            browser.close()
    finally:
        view.stop()
