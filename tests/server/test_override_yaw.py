"""POST /jobs/{id}/override with yaw_deg (issue #23): the operator's yaw makes a new revision that
keeps the pixel, is planned at that yaw (refinement and trajectory), and is what Confirm flies."""
from __future__ import annotations

import pytest

from .conftest import gt_pixel


def _planned(client):
    j = client.post("/api/v1/jobs", json={"scene_id": "demo-sample", "instruction": "put the battery in the red bin"}).json()
    gt = gt_pixel(client.app.state.console.scenes.path("demo-sample"))
    r = client.post(f"/api/v1/jobs/{j['id']}/override", json={"pixel": gt})
    assert r.status_code == 200 and r.json()["state"] == "awaiting_confirmation", r.text
    return r.json()


def test_yaw_override_is_a_new_revision_at_that_yaw(client):
    j1 = _planned(client)
    rf1 = j1["result"]["refinement"]
    assert rf1["yaw_reason"] == "held" and rf1["turn_deg"] == 0.0 and rf1["yaw_deg"] == 90.0
    r = client.post(f"/api/v1/jobs/{j1['id']}/override", json={"yaw_deg": 125.0, "via": "page"})
    assert r.status_code == 200, r.text
    j2 = r.json()
    assert j2["revision"] == 2 and j2["state"] == "awaiting_confirmation" and j2["pixel"] == j1["pixel"]
    rf2 = j2["result"]["refinement"]
    assert rf2["yaw_reason"] == "operator" and rf2["yaw_deg"] == pytest.approx(125.0) and rf2["turn_deg"] == pytest.approx(35.0)
    traj = j2["result"]["trajectory"]
    assert traj[0]["yaw_deg"] == pytest.approx(90.0) and j2["result"]["release_yaw_deg"] == pytest.approx(125.0)
    assert j2["revisions"][-1]["made_by"]["via"] == "page"
    # a yaw with a new pixel in one call; and the yaw given as a turn past 180 is the same yaw
    r = client.post(f"/api/v1/jobs/{j1['id']}/override", json={"pixel": j1["pixel"], "yaw_deg": -235.0})
    assert r.status_code == 200 and r.json()["result"]["refinement"]["yaw_deg"] == pytest.approx(125.0)


def test_override_needs_a_pixel_or_a_yaw(client):
    j1 = _planned(client)
    assert client.post(f"/api/v1/jobs/{j1['id']}/override", json={}).status_code == 422
    assert client.post(f"/api/v1/jobs/{j1['id']}/override", json={"yaw_deg": 400}).status_code == 422
    j = client.post("/api/v1/jobs", json={"scene_id": "demo-sample"}).json()   # no point yet
    r = client.post(f"/api/v1/jobs/{j['id']}/override", json={"yaw_deg": 30.0})
    assert r.status_code == 422 and r.json()["field"] == "pixel" and "pixel" in r.json()["detail"]


@pytest.mark.timeout(180)
def test_a_yaw_override_flies_on_the_simulated_vehicle_at_that_yaw(serve_factory, scenes_dir):
    """The console's real process with its simulated vehicle (MAVLink over UDP): the operator turns
    the object 35 deg; that revision is what flies, released at the planned yaw."""
    from .conftest import wait_state
    sp = serve_factory("--demo", "--no-view3d")
    c = sp.client()
    gt = gt_pixel(scenes_dir / "demo-sample")
    j = c.post("/api/v1/jobs", json={"scene_id": "demo-sample", "localizer": {"name": "click"}}).json()
    j = c.post(f"/api/v1/jobs/{j['id']}/override", json={"pixel": gt}).json()
    j = c.post(f"/api/v1/jobs/{j['id']}/override", json={"yaw_deg": 125.0}).json()
    assert j["state"] == "awaiting_confirmation" and j["revision"] == 2, j["message"]
    assert j["result"]["refinement"]["turn_deg"] == pytest.approx(35.0)
    assert c.post(f"/api/v1/jobs/{j['id']}/confirm", json={"plan_revision": 2}).status_code == 202
    done = wait_state(c, j["id"], {"done", "failed", "aborted"}, timeout_s=120)
    assert done["state"] == "done", done["message"]
    res = done["execution"]["result"]
    assert res["release_error_m"] <= 0.03 and res["release_yaw_error_deg"] <= 3.0, res
    assert res["release_yaw_deg"] == pytest.approx(125.0, abs=3.0)
