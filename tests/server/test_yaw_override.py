"""POST /jobs/{id}/override with yaw_deg (#23): a point, a yaw or both; the revision records it."""
from __future__ import annotations

import pytest

from .conftest import gt_pixel, wait_state


def test_override_by_yaw_alone_then_with_a_point(client, scenes_dir):
    j = client.post("/api/v1/jobs", json={"scene_id": "demo-sample"}).json()
    # nothing, or a yaw before any point: refused with the field to fix
    r = client.post(f"/api/v1/jobs/{j['id']}/override", json={})
    assert r.status_code == 422
    r = client.post(f"/api/v1/jobs/{j['id']}/override", json={"yaw_deg": 45})
    assert r.status_code == 422 and r.json()["field"] == "pixel" and "pixel" in r.json()["detail"]
    r = client.post(f"/api/v1/jobs/{j['id']}/override", json={"pixel": list(gt_pixel(scenes_dir / "demo-sample"))})
    j1 = r.json()
    assert r.status_code == 200 and j1["result"]["refinement"]["yaw_reason"] == "held"
    held = j1["result"]["refinement"]["yaw_deg"]
    # a yaw alone: a new revision from the same point at that yaw, turned in the transit
    j2 = client.post(f"/api/v1/jobs/{j['id']}/override", json={"yaw_deg": held + 40}).json()
    rf = j2["result"]["refinement"]
    assert j2["revision"] == 2 and j2["pixel"] == j1["pixel"]
    assert rf["yaw_reason"] == "operator" and rf["yaw_deg"] == pytest.approx(held + 40) and rf["turn_deg"] == pytest.approx(40)
    assert j2["result"]["release_yaw_deg"] == pytest.approx(held + 40, abs=1e-3)
    assert len(j2["result"]["footprint_world"]) >= 4
    assert [r["yaw_deg"] for r in j2["revisions"]] == [pytest.approx(held), pytest.approx(held + 40)]
    # out of range / not a number: 422 naming yaw_deg, the job unchanged
    for bad in (1000, "north"):
        r = client.post(f"/api/v1/jobs/{j['id']}/override", json={"yaw_deg": bad})
        assert r.status_code == 422 and "yaw_deg" in r.text
    assert client.get(f"/api/v1/jobs/{j['id']}").json()["revision"] == 2
    # a replay keeps the operator's yaw
    a = client.post(f"/api/v1/jobs/{j['id']}/abort", json={}).json()
    assert a["state"] == "aborted"
    rp = client.post(f"/api/v1/jobs/{j['id']}/replay")
    assert rp.status_code in (200, 201, 202), rp.text
    new = wait_state(client, rp.json()["id"], ("awaiting_confirmation", "failed"))
    assert new["result"]["refinement"]["yaw_deg"] == pytest.approx(held + 40)
