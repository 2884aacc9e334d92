"""Confirm says the turn (issue #23): a yaw override made through the API shows on the page as a new
revision whose Confirm text leads with the turn, in headless Chromium against `serve --demo`."""
from __future__ import annotations

import httpx
from playwright.sync_api import expect

from .conftest import TOKEN, pick_scene, shot
from .test_console import _state


def test_a_yaw_override_is_a_revision_whose_confirm_says_the_turn(page_factory, console):
    page = page_factory(console.url)
    pick_scene(page, "demo-sample", "replay")
    page.get_by_role("button", name="Run", exact=True).click()
    expect(page.get_by_test_id("plan-revision")).to_have_text("1")
    expect(_state(page)).to_have_text("awaiting confirmation")
    what = page.locator("#confirm-what")
    expect(what).not_to_contain_text("turn ")          # the held yaw: nothing to say
    job = httpx.get(console.base + "/api/v1/jobs?limit=1").json()["jobs"][0]
    r = httpx.post(f"{console.base}/api/v1/jobs/{job['id']}/override", json={"yaw_deg": 125.0},
                   headers={"Authorization": f"Bearer {TOKEN}"}, timeout=30)
    assert r.status_code == 200, r.text
    expect(page.get_by_test_id("plan-revision")).to_have_text("2")
    expect(what).to_contain_text("Fly revision 2")
    expect(what).to_contain_text("turn +35° (to yaw 125° world) in the transit, go to")
    shot(page, "confirm-turn-35")
