"""Domain errors become problem details in one place, with the status and body a client relies on."""
from __future__ import annotations

import pytest

from server import domain_errors as de
from server.errors import problem_of


@pytest.mark.parametrize("err,status,body", [
    (de.NotFound("no job 'x': list jobs with GET /api/v1/jobs"), 404,
     {"type": "not_found", "title": "Not found", "status": 404, "detail": "no job 'x': list jobs with GET /api/v1/jobs"}),
    (de.Conflict("cannot confirm a job that is failed", state="failed"), 409,
     {"type": "conflict", "title": "Conflict", "status": 409, "detail": "cannot confirm a job that is failed",
      "state": "failed"}),
    (de.StaleRevision("plan revision 1 is not the current one (2)", state="awaiting_confirmation"), 409,
     {"type": "stale_revision", "title": "Conflict", "status": 409, "detail": "plan revision 1 is not the current one (2)",
      "state": "awaiting_confirmation"}),
    (de.VehicleBusy("the vehicle is flying job abc", holder_job_id="abc"), 409,
     {"type": "vehicle_busy", "title": "Conflict", "status": 409, "detail": "the vehicle is flying job abc",
      "holder_job_id": "abc"}),
    (de.PlanRefused("outside the fence", state="awaiting_confirmation"), 409,
     {"type": "plan_refused", "title": "Conflict", "status": 409, "detail": "outside the fence",
      "state": "awaiting_confirmation"}),
    (de.NotConnected("no vehicle is connected", field="url"), 409,
     {"type": "not_connected", "title": "Conflict", "status": 409, "detail": "no vehicle is connected", "field": "url"}),
    (de.Unavailable("the 3D view is not running"), 409,
     {"type": "unavailable", "title": "Conflict", "status": 409, "detail": "the 3D view is not running"}),
    (de.InvalidInput("is outside the image", field="pixel"), 422,
     {"type": "invalid_input", "title": "Invalid input", "status": 422, "detail": "is outside the image", "field": "pixel"}),
    (de.InvalidScene("scene 's' does not load", field="scene.depth"), 422,
     {"type": "invalid_scene", "title": "Invalid input", "status": 422, "detail": "scene 's' does not load",
      "field": "scene.depth"}),
    (de.IdempotencyMismatch("used with a different request", field="Idempotency-Key"), 422,
     {"type": "idempotency_mismatch", "title": "Invalid input", "status": 422, "detail": "used with a different request",
      "field": "Idempotency-Key"}),
    (de.TooLarge("is larger than the 40 MB upload limit", field="scene_color"), 413,
     {"type": "too_large", "title": "Payload too large", "status": 413, "detail": "is larger than the 40 MB upload limit",
      "field": "scene_color"}),
])
def test_each_kind_has_its_status_and_body(err, status, body):
    assert problem_of(err) == (status, body)


def test_a_refused_transition_reaches_the_client_as_409_with_the_state(client):
    job = client.post("/api/v1/jobs", json={"scene_id": "demo-sample", "localizer": {"name": "click"}}).json()
    r = client.post(f"/api/v1/jobs/{job['id']}/confirm", json={"plan_revision": 1})
    assert r.status_code == 409 and r.headers["content-type"] == "application/json"
    assert r.json() == {"type": "conflict", "title": "Conflict", "status": 409,
                        "detail": "cannot confirm a job that is created", "state": "created"}
    r = client.get("/api/v1/jobs/nope")
    assert r.status_code == 404 and r.json() == {"type": "not_found", "title": "Not found", "status": 404,
                                                 "detail": "no job 'nope': list jobs with GET /api/v1/jobs"}
