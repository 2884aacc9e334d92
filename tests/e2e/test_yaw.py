"""Yaw in the page (#23): the plan's yaw, a turn by keyboard making a new revision whose outline on
the scene image and Confirm text show the new yaw, and that revision flying to done."""
from __future__ import annotations

import re

import httpx
from playwright.sync_api import expect

from .conftest import click_scene_pixel, gt_pixel, hold_confirm, pick_scene, shot

SCENE = "demo-sample"   # the battery: a long box, so a turn shows


def _outline(page) -> str:
    return page.locator("#scene-overlay polygon.footprint").get_attribute("points")


def test_a_yaw_set_by_keyboard_is_a_new_revision_that_flies(page_factory, console):
    page = page_factory(console.url)
    pick_scene(page, SCENE, "click")
    page.get_by_role("button", name="Run", exact=True).click()
    click_scene_pixel(page, *gt_pixel(console, SCENE), 640, 480)
    expect(page.locator("#job-state")).to_have_text("awaiting confirmation")
    expect(page.get_by_test_id("plan-revision")).to_have_text("1")
    yaw1 = float(page.get_by_test_id("plan-yaw").inner_text().rstrip("°"))
    expect(page.locator("#confirm-what")).not_to_contain_text("turn ")      # held yaw: no turn to say
    outline1 = _outline(page)
    group = page.get_by_role("group", name="Object yaw")
    expect(group).to_be_visible()
    expect(group.get_by_role("button", name="Turn left 15°")).to_be_visible()

    # "]" turns 15 deg clockwise: a new revision at yaw1 - 15 from the same point
    page.locator("body").focus()
    page.keyboard.press("]")
    expect(page.get_by_test_id("plan-revision")).to_have_text("2")
    expect(page.locator("#job-state")).to_have_text("awaiting confirmation")
    yaw2 = float(page.get_by_test_id("plan-yaw").inner_text().rstrip("°"))
    assert abs(yaw2 - (yaw1 - 15.0)) < 0.05
    expect(page.locator("#plan")).to_contain_text("set by you")
    expect(page.locator("#confirm-what")).to_contain_text(f"turn -15° (to yaw {yaw2:.0f}° world) in the transit")
    outline2 = _outline(page)
    assert outline2 and outline2 != outline1
    # the outline turned by 15 deg: its longest diagonal's direction changed by that much
    def direction(points):
        pts = [tuple(map(float, p.split(","))) for p in points.split()]
        a, b = max(((p, q) for p in pts for q in pts), key=lambda pq: (pq[0][0] - pq[1][0]) ** 2 + (pq[0][1] - pq[1][1]) ** 2)
        import math
        return math.degrees(math.atan2(b[1] - a[1], b[0] - a[0])) % 180
    assert abs(((direction(outline2) - direction(outline1)) + 90) % 180 - 90) > 3   # seen turned on the image
    # typed in the field, Enter: another revision at exactly that yaw
    field = group.get_by_role("spinbutton", name="Yaw (deg)")
    field.fill("120")
    field.press("Enter")
    expect(page.get_by_test_id("plan-revision")).to_have_text("3")
    expect(page.get_by_test_id("plan-yaw")).to_have_text("120.0°")
    expect(page.locator("#confirm-what")).to_contain_text("turn +30° (to yaw 120° world)")
    shot(page, "yaw-override-plan")
    job_id = re.search(r"job=([\w-]+)", page.url).group(1)
    revs = httpx.get(f"{console.base}/api/v1/jobs/{job_id}").json()["revisions"]
    assert [round(r["yaw_deg"], 1) for r in revs] == [round(yaw1, 1), round(yaw1 - 15, 1), 120.0]
    assert [r["made_by"]["via"] for r in revs][1:] == ["page", "page"]
    # and that revision flies
    hold_confirm(page)
    expect(page.locator("#job-state")).to_have_text("done", timeout=90_000)
    job = httpx.get(f"{console.base}/api/v1/jobs/{job_id}").json()
    assert job["execution"]["revision"] == 3
    shot(page, "yaw-override-done")
