"""The hold-to-confirm in headless Chromium against `serve --demo`: the page moving under a still,
held pointer (the sticky bar's telemetry re-wrapping, a panel re-rendering) does not end the hold;
the operator moving off the button does, and nothing flies."""
from __future__ import annotations

import re

from playwright.sync_api import expect

from .conftest import pick_scene


def _press_confirm(page):
    """Plan the sample scene, then press (and keep pressing) the centre of Confirm; (button, x, y)."""
    pick_scene(page, "demo-sample", "replay")
    page.get_by_role("button", name="Run", exact=True).click()
    expect(page.locator("#job-state")).to_have_text("awaiting confirmation", timeout=60_000)
    btn = page.get_by_role("button", name="Confirm", exact=True)
    expect(btn).to_be_enabled(timeout=60_000)
    btn.scroll_into_view_if_needed()
    box = btn.bounding_box()
    x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(x, y)
    page.mouse.down()
    return btn, x, y


def test_moving_off_a_held_confirm_ends_the_hold_and_nothing_flies(page_factory, console):
    page = page_factory(console.url)
    btn, x, y = _press_confirm(page)
    page.wait_for_timeout(500)
    page.mouse.move(x, y - 200, steps=4)       # off the button, still pressed
    page.wait_for_timeout(1800)
    page.mouse.up()
    expect(page.locator("#confirm-hint")).to_contain_text("Released too early")
    expect(page.locator("#job-state")).to_have_text("awaiting confirmation")


def test_the_page_moving_under_a_held_confirm_does_not_release_it(page_factory, console):
    page = page_factory(console.url)
    btn, _, _ = _press_confirm(page)
    page.wait_for_timeout(400)
    # what a re-wrapping banner does: everything below it moves 40 px while the pointer stays put
    page.evaluate("""() => { const d = document.createElement('div'); d.style.height = '40px';
                             document.querySelector('.layout').prepend(d); }""")
    expect(btn).to_have_class(re.compile(r"\bholding\b"))            # still held after the shift
    expect(btn).not_to_have_class(re.compile(r"\bholding\b"), timeout=20_000)   # the hold ran its 1.5 s
    page.mouse.up()
    expect(page.locator("#job-state")).to_have_text("executing", timeout=20_000)
    expect(page.locator("#job-state")).to_have_text("done", timeout=90_000)
