"""The page's task panel (static/task.js) in headless Chromium against `serve --demo`: a two-step
task shows its steps, the running step's job opens from the panel and flies after the page's
Confirm, and the panel follows the task to its next step."""
from __future__ import annotations

from playwright.sync_api import expect

from aermani_client import Client

from .conftest import TOKEN, hold_confirm


def test_the_panel_shows_the_task_and_opens_the_running_step(page_factory, console):
    with Client(console.base, token=TOKEN) as c:
        task = c.create_task([{"instruction": "place the battery in the red bin", "scene_id": "demo-sample",
                               "localizer": {"name": "replay"}},
                              {"instruction": "put the spice jar on the cardboard box", "scene_id": "demo-direct-surface",
                               "localizer": {"name": "replay"}}], name="two placements")
        page = page_factory(console.url)
        panel = page.get_by_role("region", name="Task")
        expect(panel).to_be_visible()
        expect(panel).to_contain_text("two placements · running")
        steps = panel.get_by_role("list", name="Task steps").get_by_role("listitem")
        expect(steps).to_have_count(2)
        expect(steps.nth(0)).to_contain_text("running: awaiting confirmation", timeout=60_000)
        expect(steps.nth(1)).to_contain_text("pending")
        page.get_by_role("button", name="Open the job of step 1").click()
        expect(page.locator("#job-state")).to_have_text("awaiting confirmation")
        hold_confirm(page)
        expect(steps.nth(0)).to_contain_text("done", timeout=90_000)
        expect(steps.nth(1)).to_contain_text("running", timeout=30_000)
        c.abort_task(task.id, "test over")
        expect(panel).to_contain_text("two placements · aborted", timeout=30_000)
        assert c.task(task.id).failed_step == 1
