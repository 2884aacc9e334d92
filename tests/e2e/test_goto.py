"""Go to a viewpoint in Chromium against `serve --demo`: Plan move says what would fly and moves
nothing; only holding "Confirm move" flies it, and the vehicle bar's body position reaches the target."""
from __future__ import annotations

import re
import time

import httpx
import numpy as np
from playwright.sync_api import expect

from .conftest import hold_confirm, shot


def _bar_body(page) -> np.ndarray:
    txt = page.locator("#vehicle-body").inner_text()
    return np.array([float(x) for x in re.findall(r"-?\d+\.\d+", txt)])


def test_plan_a_move_hold_confirm_move_and_the_vehicle_bar_reaches_the_target(page_factory, console):
    page = page_factory(console.url)
    expect(page.locator("#camera-card")).to_be_visible(timeout=60_000)
    expect(page.locator("#vehicle-word")).to_have_text(re.compile("READY"), timeout=60_000)
    expect(page.locator("#vehicle-body")).to_have_text(re.compile(r"\d"), timeout=30_000)
    p0 = np.asarray(httpx.get(f"{console.base}/api/v1/vehicle").json()["p_body_world"])
    target = np.round(p0 + np.array([0.3, 0.25, 0.2]), 2)
    for axis, value in zip("xyz", target):
        page.get_by_label(f"Go to {axis} (m)", exact=True).fill(f"{value:.2f}")
    page.get_by_role("button", name="Plan move", exact=True).click()
    what = page.locator("#goto-what")
    expect(what).to_contain_text(f"Move the simulated vehicle to ({target[0]:.2f}, {target[1]:.2f}, {target[2]:.2f}) m, about")
    assert re.search(r"about \d+ s", what.inner_text())
    confirm = page.get_by_role("button", name="Confirm move", exact=True)
    expect(confirm).to_be_enabled()
    shot(page, "goto-planned")
    time.sleep(1.5)
    assert np.linalg.norm(_bar_body(page) - p0) < 0.03, "a planned move moved the vehicle"
    confirm.click()   # a click is no hold: nothing flies
    time.sleep(0.5)
    assert httpx.get(f"{console.base}/api/v1/vehicle").json()["move"]["state"] == "pending"

    hold_confirm(page, name="Confirm move")
    expect(what).to_contain_text("Moving the simulated vehicle", timeout=10_000)
    expect(what).to_contain_text("done", timeout=60_000)
    page.wait_for_timeout(1200)
    assert np.linalg.norm(_bar_body(page) - target) <= 0.03, (_bar_body(page), target)
    shot(page, "goto-done")
