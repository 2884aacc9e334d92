"""The operator page end to end in headless Chromium against `serve --demo`:
(a) Click mode to done, (b) replay with the marker circled, (c) override makes a new revision and
that one flies, (d) a failed localization is rescued by a click, (e) Abort in the descent holds,
(f) without WebGL the page still completes (a), (i) the path on the scene image has the 3D view's colours. Screenshots under build/test-artifacts/e2e/."""
from __future__ import annotations

import re

import httpx
from playwright.sync_api import expect

from .conftest import TOKEN, click_scene_pixel, gt_pixel, hold_confirm, pick_scene, shot


def _state(page):
    return page.locator("#job-state")


def _click_flow_to_done(page, console, name: str):
    scene = "demo-direct-surface"
    pick_scene(page, scene, "click", "put the spice jar on the cardboard box")
    page.get_by_role("button", name="Run", exact=True).click()
    expect(_state(page)).to_have_text("created")
    expect(page.locator("#status-box")).to_contain_text("Waiting for your click")
    u, v = gt_pixel(console, scene)
    click_scene_pixel(page, u, v, 1280, 720)
    expect(_state(page)).to_have_text("awaiting confirmation")
    expect(page.get_by_test_id("plan-revision")).to_have_text("1")
    what = page.locator("#confirm-what")
    expect(what).to_contain_text("Fly revision 1 on the simulated vehicle")
    expect(what).to_contain_text('with profile "sim" (fence box')   # the vehicle profile the flight uses
    expect(what).to_contain_text("release at")
    expect(page.locator("#vehicle-facts")).to_contain_text("profile sim")
    shot(page, f"{name}-1-plan")
    # a single click never confirms
    page.get_by_role("button", name="Confirm", exact=True).click()
    page.wait_for_timeout(400)
    expect(_state(page)).to_have_text("awaiting confirmation")
    hold_confirm(page)
    expect(_state(page)).to_have_text("executing")
    expect(page.locator("#phases li.now")).to_be_visible(timeout=20_000)
    expect(page.locator("#flight-facts")).to_contain_text("Gripper at")
    shot(page, f"{name}-2-flying")
    expect(_state(page)).to_have_text("done", timeout=90_000)
    expect(page.get_by_test_id("outcome-status")).to_contain_text("done")
    err_cm = float(re.search(r"([\d.]+) cm", page.get_by_test_id("release-error").inner_text()).group(1))
    assert err_cm <= 3.0
    expect(page.locator("#outcome")).to_contain_text("simulated drop")
    expect(page.locator("#height-plot svg")).to_be_visible()
    shot(page, f"{name}-3-done")
    # state from the server only: a reload shows the same job in the same state
    page.reload()
    expect(_state(page)).to_have_text("done")
    expect(page.get_by_test_id("release-error")).to_be_visible()
    return page


def test_a_click_mode_to_done(page_factory, console):
    page = page_factory(console.url)
    _click_flow_to_done(page, console, "a-click")
    expect(page.locator("#view3d-off")).to_contain_text("3D view off")


def test_b_replay_shows_the_edit_with_the_marker_circled(page_factory, console):
    page = page_factory(console.url)
    pick_scene(page, "demo-sample", "replay")
    page.get_by_role("button", name="Run", exact=True).click()
    expect(_state(page)).to_have_text("awaiting confirmation")
    edit = page.get_by_role("img", name="Edited image with the detected marker circled")
    expect(edit).to_be_visible()
    src = edit.get_attribute("src")
    png = httpx.get(console.base + src).content
    import cv2
    import numpy as np
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    job = httpx.get(console.base + "/api/v1/jobs?limit=1").json()["jobs"][0]
    u, v = (int(round(x)) for x in job["pixel"])
    patch = img[max(0, v - 30):v + 30, max(0, u - 30):u + 30]
    assert ((patch[..., 2] > 200) & (patch[..., 0] > 200) & (patch[..., 1] < 80)).sum() > 30   # magenta ring at the dot
    assert job["localization"]["backend"] == "replay" and job["status"] == "ok"
    expect(page.locator("#plan")).to_contain_text("P*")
    expect(page.locator("#stages li.done")).to_have_count(6)
    shot(page, "b-replay")


def test_c_override_makes_a_new_revision_and_that_one_flies(page_factory, console):
    page = page_factory(console.url)
    scene = "demo-sample"
    pick_scene(page, scene, "replay")
    page.get_by_role("button", name="Run", exact=True).click()
    expect(page.get_by_test_id("plan-revision")).to_have_text("1")
    expect(_state(page)).to_have_text("awaiting confirmation")   # "planned" comes first, and refuses a click
    u, v = gt_pixel(console, scene)
    click_scene_pixel(page, u + 12, v + 6, 640, 480)
    expect(page.get_by_test_id("plan-revision")).to_have_text("2")
    expect(page.locator("#confirm-what")).to_contain_text("Fly revision 2")
    shot(page, "c-override-rev2")
    hold_confirm(page)
    expect(_state(page)).to_have_text("done", timeout=90_000)
    job = httpx.get(console.base + "/api/v1/jobs?limit=1").json()["jobs"][0]
    assert job["execution"]["revision"] == 2 and job["revision"] == 2
    assert job["result"]["source"] == "click"


def test_d_failed_localization_is_rescued_by_a_click(page_factory, console):
    page = page_factory(console.url)
    scene = "demo-no-dot"
    pick_scene(page, scene, "replay")
    page.get_by_role("button", name="Run", exact=True).click()
    expect(_state(page)).to_have_text("failed")
    box = page.locator("#status-box")
    expect(box).to_contain_text("no_marker")
    expect(box).to_contain_text("click the placement point")      # what the operator can do
    expect(box).to_have_attribute("role", "alert")
    expect(page.get_by_role("button", name="Confirm", exact=True)).to_be_disabled()
    shot(page, "d-failed")
    u, v = gt_pixel(console, scene)
    click_scene_pixel(page, u, v, 640, 480)
    expect(_state(page)).to_have_text("awaiting confirmation")
    expect(page.get_by_role("button", name="Confirm", exact=True)).to_be_enabled()
    expect(page.get_by_test_id("plan-revision")).to_have_text("2")
    shot(page, "d-rescued")


def test_e_abort_during_the_descent_holds(page_factory, console):
    page = page_factory(console.url)
    scene = "demo-sample"
    pick_scene(page, scene, "click")
    u, v = gt_pixel(console, scene)
    click_scene_pixel(page, u, v, 640, 480)          # no job open: the click creates a Click-mode job
    expect(_state(page)).to_have_text("awaiting confirmation")
    hold_confirm(page)
    expect(page.locator("#phases li.now", has_text="descent")).to_be_visible(timeout=60_000)
    page.keyboard.press("Escape")                   # Abort is bound to Escape
    expect(page.locator("#status-box")).to_contain_text("the vehicle will hold")
    expect(_state(page)).to_have_text("aborted", timeout=30_000)
    expect(page.get_by_test_id("outcome-status")).to_contain_text("aborted")
    shot(page, "e-aborted")
    v1 = httpx.get(console.base + "/api/v1/vehicle").json()
    page.wait_for_timeout(1500)
    v2 = httpx.get(console.base + "/api/v1/vehicle").json()
    assert v2["flight_mode"] == "HOLD" and v2["holder_job_id"] is None
    assert max(abs(a - b) for a, b in zip(v1["p_body_world"], v2["p_body_world"])) < 0.05
    job = httpx.get(console.base + "/api/v1/jobs?limit=1").json()["jobs"][0]
    assert job["execution"]["result"]["release_p_world"] is None


def test_f_without_webgl_the_page_still_completes(page_factory, console3d):
    page = page_factory(console3d.url, webgl=False)
    expect(page.locator("#view3d-off")).to_contain_text("no WebGL")
    expect(page.locator("#view3d")).to_be_hidden()
    _click_flow_to_done(page, console3d, "f-no-webgl")


def test_keyboard_names_and_focus(page_factory, console):
    page = page_factory(console.url)
    for role, name in (("textbox", "Instruction"), ("combobox", "Scene"), ("combobox", "Localizer"), ("button", "Run"),
                       ("button", "Confirm"), ("button", "Abort"), ("img", "Scene image")):
        expect(page.get_by_role(role, name=name, exact=True)).to_have_count(1)
    page.get_by_role("combobox", name="Scene", exact=True).focus()
    outline = page.evaluate("getComputedStyle(document.activeElement).outlineStyle")
    page.keyboard.press("Tab")
    assert outline != "none" or page.evaluate("getComputedStyle(document.activeElement).outlineStyle") != "none"
    # a mutation without the token is refused in words, nothing is created
    page2 = page_factory(console.base + "/")
    expect(page2.locator("#alert")).to_contain_text("No token")
    expect(page2.get_by_role("button", name="Run", exact=True)).to_be_disabled()
    assert TOKEN


def test_g_3d_view_in_the_page_draws_the_plan_and_a_3d_click_overrides(page_factory, console3d):
    """The 3D view embedded in the page (viser iframe, SwiftShader WebGL): the plan's colours are
    on its canvas after a click on the scene image, and a click on the scene in 3D makes a new
    revision through the same override path."""
    from server.view3d import COLOURS

    from .browser import canvas_rgb, colour_fraction, dismiss_viser_notifications, wait_for_node_shown, wait_for_viser
    page = page_factory(console3d.url)
    expect(page.locator("#view3d")).to_be_visible()
    scene = "demo-sample"
    pick_scene(page, scene, "click")
    frame = page.frame_locator("#view3d")
    view = next(f for f in page.frames if f != page.main_frame)
    u, v = gt_pixel(console3d, scene)
    click_scene_pixel(page, u, v, 640, 480)
    expect(_state(page)).to_have_text("awaiting confirmation")
    wait_for_viser(view, ("/scene/cloud", "/plan/trajectory/descent"), timeout_ms=60_000)
    wait_for_node_shown(view, "/plan/trajectory/descent", timeout_ms=60_000)
    dismiss_viser_notifications(view)
    page.wait_for_timeout(1500)
    img = canvas_rgb(view)
    found = {k: colour_fraction(img, COLOURS[k], tol=45) for k in ("transit", "descent", "p_star")}
    assert found["descent"] > 1e-4 and found["transit"] > 1e-4, found
    assert img.std() > 10                                  # a rendered scene, not a blank canvas
    shot(page, "g-3d-view")
    # a click on the scene in 3D: aim at the canvas centre-ish area where the table is
    canvas = frame.locator("canvas").first
    box = canvas.bounding_box()
    before = httpx.get(console3d.base + "/api/v1/jobs?limit=1").json()["jobs"][0]["revision"]
    for dx, dy in ((0.5, 0.62), (0.45, 0.7), (0.55, 0.55), (0.5, 0.75)):
        page.mouse.click(box["x"] + box["width"] * dx, box["y"] + box["height"] * dy)
        try:
            expect(page.get_by_test_id("plan-revision")).to_have_text(str(before + 1), timeout=8000)
            break
        except AssertionError:
            continue
    job = httpx.get(console3d.base + "/api/v1/jobs?limit=1").json()["jobs"][0]
    assert job["revision"] == before + 1 and job["result"]["source"] == "click"
    assert job["result"]["made_by"]["via"] == "3d" and job["result"]["made_by"]["session"]   # the view's session
    expect(page.locator("#plan")).to_contain_text("click in the 3D view")
    shot(page, "g-3d-click-override")


def test_h_object_view_click_segments_and_the_job_uses_the_mask(page_factory, console):
    import cv2
    import numpy as np
    scene = "demo-relative-positioning"
    root = console.root / "data" / "scenes" / scene
    gt = cv2.imread(str(root / "object_mask.png"), cv2.IMREAD_GRAYSCALE) > 0
    (root / "object_mask.png").rename(root / "object_mask.gt.png")      # as if uploaded without a mask
    import json
    doc = json.loads((root / "task.json").read_text())
    doc["object"].pop("mask")
    (root / "task.json").write_text(json.dumps(doc))
    page = page_factory(console.url)
    pick_scene(page, scene, "click")
    page.locator("#object-card summary").click()
    img = page.get_by_role("img", name="Held object view with its mask")
    expect(img).to_be_visible()
    page.wait_for_function("document.getElementById('object-img').naturalWidth > 0")
    vv, uu = np.nonzero(gt)
    h, w = gt.shape
    box = img.bounding_box()
    img.click(position={"x": uu.mean() / w * box["width"], "y": vv.mean() / h * box["height"]})
    expect(page.locator("#segment-status")).to_contain_text("mask stored")
    page.wait_for_function("(() => { const i = document.getElementById('object-img'); "
                           "return i.src.includes('object_mask_overlay') && i.complete && i.naturalWidth > 0; })()")
    shot(page, "h-object-mask")
    m = cv2.imread(str(root / "object_mask.png"), cv2.IMREAD_GRAYSCALE) > 0
    assert (m & gt).sum() / (m | gt).sum() > 0.8
    u, v = gt_pixel(console, scene)
    click_scene_pixel(page, u, v, 1280, 720)
    expect(_state(page)).to_have_text("awaiting confirmation")
    job = httpx.get(console.base + "/api/v1/jobs?limit=1").json()["jobs"][0]
    assert job["scene_id"] == scene and job["result"]["object"]["n_points"] > 50


_LEGEND = "Colours of the plan on the scene image"
_SWATCHES = """() => [...document.querySelectorAll('#scene-legend li:not([hidden])')].map((li) =>
  [li.textContent, getComputedStyle(li.querySelector('.swatch')).getPropertyValue('--c').trim()])"""
_STROKES = "() => [...new Set([...document.querySelectorAll('#scene-overlay line')].map((l) => l.getAttribute('stroke')))]"


def _plan_on_scene(page, console):
    pick_scene(page, "demo-direct-surface", "click")
    click_scene_pixel(page, *gt_pixel(console, "demo-direct-surface"), 1280, 720)
    expect(_state(page)).to_have_text("awaiting confirmation")
    expect(page.get_by_role("list", name=_LEGEND)).to_be_visible()


def test_i_the_path_on_the_scene_image_has_the_3d_views_colours_and_a_key(page_factory, console):
    """One palette: the phases (in order) and the P_init/P* colours of the path drawn on the scene
    image come from /api/v1/info, or, from a console whose info lacks them, are the 3D view's own."""
    from server.view3d import COLOURS, PHASES
    hexed = {k: "#%02x%02x%02x" % v for k, v in COLOURS.items()}
    page = page_factory(console.url)
    _plan_on_scene(page, console)
    assert page.evaluate(_SWATCHES) == [[p, hexed[p]] for p in PHASES] + [["P_init", hexed["p_init"]], ["P*", hexed["p_star"]]]
    strokes = page.evaluate(_STROKES)
    assert strokes and set(strokes) <= {hexed[p] for p in PHASES}
    shot(page, "i-scene-path-key")

    # what info says wins: another order and other colours are drawn as given
    given = [{"name": "descent", "colour": "#112233"}, {"name": "transit", "colour": "#445566"},
             {"name": "retract", "colour": "#778899"}, {"name": "release", "colour": "#aabbcc"}]

    def info(route):
        doc = route.fetch().json()
        route.fulfill(json={**doc, "phases": given, "colours": {**doc.get("colours", {}), "p_init": "#010203", "p_star": "#040506"}})
    page.route("**/api/v1/info", info)
    page.reload()
    _plan_on_scene(page, console)
    assert page.evaluate(_SWATCHES) == [[p["name"], p["colour"]] for p in given] + [["P_init", "#010203"], ["P*", "#040506"]]
    strokes = page.evaluate(_STROKES)
    assert strokes and set(strokes) <= {p["colour"] for p in given}
    assert page.locator("#scene-overlay circle[stroke='#010203']").count() == 1
