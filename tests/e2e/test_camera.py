"""The drone's own view in Chromium against `serve --demo` (the simulated vehicle hovering with its
camera; 3D view on, SwiftShader WebGL): Capture -> click on the captured image -> hold Confirm ->
done -> the check by looking shown; then a second placement beside the first object from a new
capture, where the first object is in the capture and in the 3D view, and the refinement keeps
the second clear of it."""
from __future__ import annotations

import re

import httpx
import numpy as np
from playwright.sync_api import expect

from .conftest import click_scene_pixel, hold_confirm, shot

BIN_FLOOR_WORLD = np.array([1.55, 0.28, 0.762])   # the demo world's red bin (pipeline/bench/sample.py)


def _overlap_m(a: np.ndarray, b: np.ndarray) -> float:
    """How deep two convex outlines (K, 2) overlap along their least-overlapping axis (<= 0: apart)."""
    depth = np.inf
    for poly in (a, b):
        e = np.roll(poly, -1, axis=0) - poly
        for n in np.stack([-e[:, 1], e[:, 0]], axis=1):
            if np.hypot(*n) < 1e-9:
                continue
            n = n / np.hypot(*n)
            pa, pb = a @ n, b @ n
            depth = min(depth, min(pa.max(), pb.max()) - max(pa.min(), pb.min()))
    return float(depth)


def _project(scene: dict, p_world) -> tuple[float, float]:
    from pipeline.geometry import CameraIntrinsics, project_world
    uv, _ = project_world(np.asarray(p_world, float)[None], CameraIntrinsics.from_dict(scene["intrinsics"]),
                          np.asarray(scene["T_world_cam"]))
    return float(uv[0, 0]), float(uv[0, 1])


def _capture(page, base: str) -> dict:
    """Press Capture; the new scene is selected and marked captured. Returns its detail."""
    before = page.locator("#scene").input_value()
    page.get_by_role("button", name="Capture", exact=True).click()
    page.wait_for_function("(b) => document.getElementById('scene').value !== b && "
                           "document.getElementById('scene').value.startsWith('cap-')", arg=before)
    sid = page.locator("#scene").input_value()
    page.wait_for_function(f"document.getElementById('scene-img').dataset.loadedScene === {sid!r}")
    expect(page.locator("#scene option:checked")).to_contain_text("captured")
    expect(page.locator("#scene-note")).to_contain_text('captured by camera "sim"')
    return httpx.get(f"{base}/api/v1/scenes/{sid}").json()


def _place(page, scene: dict, p_world, name: str) -> dict:
    click_scene_pixel(page, *_project(scene, p_world), scene["width"], scene["height"])
    expect(page.locator("#job-state")).to_have_text("awaiting confirmation")
    expect(page.locator("#confirm-what")).to_contain_text("fly back to the viewpoint and look")
    shot(page, f"{name}-plan")
    hold_confirm(page)
    expect(page.locator("#job-state")).to_have_text("executing")
    expect(page.locator("#job-state")).to_have_text("done", timeout=120_000)
    ver = page.get_by_test_id("verification")
    expect(ver).to_contain_text("placed object seen")
    cm = float(re.search(r"seen ([\d.]+) cm from P\*", ver.inner_text()).group(1))
    assert cm <= 2.0
    shot(page, f"{name}-done")
    job_id = re.search(r"job=([0-9a-f]+)", page.url).group(1)
    return httpx.get(f"{page.url.split('/#')[0]}/api/v1/jobs/{job_id}").json()


def test_capture_place_verify_then_place_beside_the_first(page_factory, console3d):
    from .browser import canvas_rgb, colour_fraction, dismiss_viser_notifications, wait_for_node_shown, wait_for_viser
    page = page_factory(console3d.url)
    # the camera panel is live before anything is run
    preview = page.get_by_role("img", name="Live view from the drone's camera")
    expect(preview).to_be_visible()
    page.wait_for_function("document.getElementById('camera-preview').naturalWidth > 0", timeout=60_000)
    first = _capture(page, console3d.base)
    # the 3D view shows the capture and the vehicle before any job plans
    view = next(f for f in page.frames if f != page.main_frame)
    wait_for_viser(view, ("/scene/cloud", "/vehicle/body"), timeout_ms=90_000)
    job1 = _place(page, first, BIN_FLOOR_WORLD, "cam-1")
    wait_for_node_shown(view, "/verify/seen", timeout_ms=30_000)
    v1 = job1["execution"]["verification"]
    assert v1["seen"] and v1["before"] == "preflight"
    p1 = np.asarray(v1["p_seen_world"])

    # a new capture: the first object is in it (its top where it was seen, the battery's yellow)
    second = _capture(page, console3d.base)
    u, v = (int(round(x)) for x in _project(second, p1 + [0, 0, 0.035]))
    from pipeline.task import load_task
    task = load_task(console3d.root / "data" / "scenes" / second["id"])
    rgb = task.scene.color[v - 2:v + 3, u - 2:u + 3].reshape(-1, 3).astype(int)
    assert (rgb[:, 0] > rgb[:, 2] + 60).mean() > 0.5, rgb   # yellow, not the red bin's floor
    # ... and in the 3D view: the scene cloud of the new capture holds the yellow of the object
    wait_for_viser(view, ("/scene/cloud",), timeout_ms=60_000)
    dismiss_viser_notifications(view)
    page.wait_for_timeout(1500)
    img = canvas_rgb(view)
    assert colour_fraction(img, (200, 170, 30), tol=60) > 2e-5
    # beside it on the bin floor, close enough that the battery would overlap it: refinement moves it clear
    job2 = _place(page, second, p1 + [0.0, -0.065, 0.0], "cam-2")
    p2 = np.asarray(job2["p_star_world"])
    # the footprints (the plans' outlines at their yaws; the first where it was seen) do not overlap
    # by more than the 6 mm the cells and the noise allow - refinement may have turned the second
    first = np.asarray(job1["result"]["footprint_world"])[:, :2] + (p1 - np.asarray(job1["p_star_world"]))[:2]
    assert _overlap_m(first, np.asarray(job2["result"]["footprint_world"])[:, :2]) < 0.006, (p1, p2)
    assert abs(p2[2] - p1[2]) < 0.015                                              # beside it, not on it
    assert "sideways" in job2["result"]["refinement"]["message"]
    v2 = job2["execution"]["verification"]
    assert v2["seen"] and np.linalg.norm(np.asarray(v2["p_seen_world"]) - p2) <= 0.02
    wait_for_node_shown(view, "/verify/seen", timeout_ms=30_000)   # the 3D view draws where it was seen
