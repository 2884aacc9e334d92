"""The page where reads are protected (issue #25): the console behind a reverse proxy on this
machine (AERMANI_SERVE_PROTECT_READS=true; bound beyond loopback it is the default). The operator's
page still loads its images and event streams (the session cookie), says which mode it is in, and
plans; a watcher's URL (#read=...) watches but cannot run; a page without a token is told why."""
from __future__ import annotations

import httpx
import pytest
from playwright.sync_api import expect

from .conftest import _console, click_scene_pixel, gt_pixel, shot

READ = "e2e-read-token-0123456789"


@pytest.fixture(scope="module")
def protected(demo_data):
    c = _console(demo_data, view3d=False, env={"AERMANI_SERVE_PROTECT_READS": "true", "AERMANI_SERVE_READ_TOKEN": READ})
    yield c
    c.stop()


def test_operator_watcher_and_anonymous_pages_with_protected_reads(page_factory, protected):
    assert httpx.get(protected.base + "/api/v1/jobs").status_code == 401
    page = page_factory(protected.url)
    expect(page.get_by_role("status", name="Access mode")).to_have_text("loopback · reads need a token")
    scene = "demo-direct-surface"
    page.get_by_role("combobox", name="Scene", exact=True).select_option(scene)
    page.get_by_role("combobox", name="Localizer", exact=True).select_option("click")
    page.wait_for_function(f"document.getElementById('scene-img').dataset.loadedScene === {scene!r}")
    assert page.evaluate("document.getElementById('scene-img').naturalWidth") == 1280   # the image came (cookie)
    u, v = gt_pixel(protected, scene)
    click_scene_pixel(page, u, v, 1280, 720)
    expect(page.locator("#job-state")).to_have_text("awaiting confirmation")        # the job's stream came
    expect(page.get_by_role("status", name="Vehicle status")).to_contain_text("READY")  # the vehicle's too
    shot(page, "protected-operator")
    job_id = httpx.get(protected.base + "/api/v1/jobs?limit=1", headers={"Authorization": f"Bearer {READ}"}).json()["jobs"][0]["id"]
    # a watcher's URL: sees the job, cannot run
    watcher = page_factory(f"{protected.base}/#read={READ}&job={job_id}")
    expect(watcher.locator("#job-state")).to_have_text("awaiting confirmation")
    expect(watcher.get_by_role("button", name="Run", exact=True)).to_be_disabled()
    expect(watcher.locator("#alert")).to_contain_text("No token")
    # no token at all: told what is needed, nothing shown
    anon = page_factory(protected.base + "/", ignore=("401",))
    expect(anon.locator("#alert")).to_contain_text("reads need a token")
    expect(anon.get_by_role("status", name="Access mode")).to_have_text("locked · a token is needed")
    shot(anon, "protected-anonymous")
