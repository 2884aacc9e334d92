"""A planner's request to confirm, and the operator's decline (server/confirmations.py): recorded
on the job and on its stream, nothing flies, the job stays open, stale revisions are refused."""
from __future__ import annotations

from .conftest import gt_pixel, wait_state


def _planned(client, scenes_dir):
    gt = gt_pixel(scenes_dir / "demo-sample")
    j = client.post("/api/v1/jobs", json={"scene_id": "demo-sample", "localizer": {"name": "click", "config": {"pixel": gt}}}).json()
    return wait_state(client, j["id"], {"awaiting_confirmation", "failed"})


def test_request_then_decline_records_both_and_flies_nothing(client, scenes_dir):
    j = _planned(client, scenes_dir)
    assert j["state"] == "awaiting_confirmation"
    r = client.post(f"/api/v1/jobs/{j['id']}/request-confirmation", json={"plan_revision": 1, "by": "agent-7", "note": "bin is clear"})
    assert r.status_code == 200, r.text
    assert r.json()["confirmation_request"]["by"] == "agent-7" and r.json()["state"] == "awaiting_confirmation"
    stale = client.post(f"/api/v1/jobs/{j['id']}/decline", json={"plan_revision": 2})
    assert stale.status_code == 409 and stale.json()["type"] == "stale_revision"
    r = client.post(f"/api/v1/jobs/{j['id']}/decline", json={"plan_revision": 1, "reason": "wrong bin"})
    assert r.status_code == 200
    job = r.json()
    assert job["declined"]["revision"] == 1 and job["declined"]["reason"] == "wrong bin"
    assert job["state"] == "awaiting_confirmation" and job["execution"] is None
    kinds = [e["kind"] for e in client.app.state.console.store._call_sync(0, client.app.state.console.store.store.events_after, j["id"], 0)]
    assert kinds.count("confirmation") == 2
    # a new revision is not declined: the operator sees it fresh
    px = job["pixel"]
    j2 = client.post(f"/api/v1/jobs/{j['id']}/override", json={"pixel": [px[0] + 3, px[1]]}).json()
    assert j2["revision"] == 2 and j2["declined"]["revision"] == 1


def test_decline_needs_a_plan_and_the_token(client, scenes_dir):
    j = client.post("/api/v1/jobs", json={"scene_id": "demo-sample"}).json()     # Click mode, no pixel: created
    r = client.post(f"/api/v1/jobs/{j['id']}/decline", json={"plan_revision": 0})
    assert r.status_code == 409 and r.json()["state"] == "created"
    r = client.post(f"/api/v1/jobs/{j['id']}/decline", json={"plan_revision": 0}, headers={"Authorization": ""})
    assert r.status_code == 401
