"""A transit through space the scene camera did not see free (#21) is named before the operator
flies it: Confirm's text, the plan's row, and a dashed crimson stretch on the scene image with its
key - on a scene uploaded with a wide depth hole above the table, which the path must cross."""
from __future__ import annotations

import io
import re
import zipfile

import cv2
import httpx
from playwright.sync_api import expect

from .conftest import TOKEN, click_scene_pixel, gt_pixel, pick_scene, shot

SCENE = "demo-direct-surface"


def _upload_with_a_hole(console) -> str:
    """The demo scene with no depth in a wide enclosed region over the table (a black board): the
    approach above the target, and every way to it, lie in front of it - unseen."""
    src = console.root / "data" / "scenes" / SCENE
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for p in src.iterdir():
            data = p.read_bytes()
            if p.name == "scene_depth.png":
                d = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
                d[20:290, 20:d.shape[1] - 20] = 0
                data = cv2.imencode(".png", d)[1].tobytes()
            z.writestr(f"hole/{p.name}", data)
    r = httpx.post(f"{console.base}/api/v1/scenes", headers={"Authorization": f"Bearer {TOKEN}"},
                   files={"task_zip": ("t.zip", buf.getvalue(), "application/zip")},
                   data={"scene_id": "board-over-table", "label": "Board over the table (depth hole)"})
    assert r.status_code == 201, r.text
    return r.json()["id"]


def test_unseen_transit_is_shown_on_the_scene_and_named_by_confirm(page_factory, console):
    sid = _upload_with_a_hole(console)
    assert (console.root / "data" / "scenes" / sid / "scene_depth.png").exists()
    page = page_factory(console.url)
    pick_scene(page, sid, "click")
    page.get_by_role("button", name="Run", exact=True).click()
    click_scene_pixel(page, *gt_pixel(console, SCENE), 1280, 720)
    expect(page.locator("#job-state")).to_have_text("awaiting confirmation")
    what = page.locator("#confirm-what")
    expect(what).to_contain_text("of the transit crosses space the camera has not seen")
    m = float(re.search(r"([\d.]+) m of the transit crosses", what.inner_text()).group(1))
    newest = httpx.get(f"{console.base}/api/v1/jobs", params={"limit": 1}).json()["jobs"][0]
    job = httpx.get(f"{console.base}/api/v1/jobs/{newest['id']}").json()
    assert abs(m - job["result"]["plan"]["unseen_transit_m"]) < 0.006 and m > 0.05
    expect(page.locator("#plan")).to_contain_text("Unseen transit")
    key = page.locator('#scene-legend li[data-key="unseen"]')
    expect(key).to_be_visible()
    expect(key).to_contain_text("unseen transit")
    colour = httpx.get(f"{console.base}/api/v1/info").json()["colours"]["unseen"]
    assert page.locator(f"#scene-overlay line[stroke='{colour}']").count() == len(job["result"]["plan"]["unseen_spans_world"]) >= 1
    shot(page, "unseen-transit-plan")
    # a plan through seen space: no stretch, no key, no words
    page.get_by_role("combobox", name="Scene", exact=True).select_option(SCENE)
    page.wait_for_function(f"document.getElementById('scene-img').dataset.loadedScene === {SCENE!r}")
    page.get_by_role("button", name="Run", exact=True).click()
    click_scene_pixel(page, *gt_pixel(console, SCENE), 1280, 720)
    expect(page.get_by_test_id("plan-revision")).to_have_text("1")
    expect(page.locator("#job-state")).to_have_text("awaiting confirmation")
    expect(what).not_to_contain_text("not seen")
    expect(key).to_be_hidden()
