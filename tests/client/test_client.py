"""aermani_client against a real `serve --demo` (the simulated vehicle over MAVLink/UDP): scenes,
jobs through override, a stale confirm's problem details, a flight to done, artefacts, replay,
the SSE streams as async iterators, abort, the vehicle, and the errors a planner meets."""
from __future__ import annotations

import socket

import httpx
import pytest

from aermani_client import ApiProblem, AsyncClient, Client, ConsoleUnreachable

from .conftest import TOKEN

PNG = b"\x89PNG\r\n\x1a\n"


def test_scenes_and_images(console):
    with Client(console.url) as c:                      # the printed URL: the token comes from its fragment
        assert c.token == TOKEN
        ids = {s.id for s in c.scenes()}
        assert {"demo-sample", "demo-direct-surface"} <= ids
        d = c.scene("demo-sample")
        assert d.width == 640 and "color" in d.images
        assert c.scene_image("demo-sample", "color").startswith(PNG)
        assert {lo.name for lo in c.localizers()} >= {"click", "replay"}
        assert c.info().demo is True


def test_sync_job_override_stale_confirm_fly_and_replay(console):
    with Client(console.base, token=TOKEN) as c:
        job = c.create_job("demo-sample", localizer="replay")
        assert job.state == "localizing"
        job = c.wait_for(job.id, "awaiting_confirmation", 120)
        assert job.state == "awaiting_confirmation" and job.revision == 1 and job.p_star_world is not None
        px = job.pixel
        job = c.override(job.id, (px[0] + 4, px[1]))
        assert job.revision == 2 and job.revisions[-1].made_by.via == "api"
        with pytest.raises(ApiProblem) as e:
            c.confirm(job.id, 1)
        assert e.value.status == 409 and e.value.type == "stale_revision" and e.value.state == "awaiting_confirmation"
        assert "revision 1 is not the current one" in e.value.detail
        c.confirm(job.id, 2)
        job = c.wait_for(job.id, "done", 120)
        assert job.state == "done" and job.execution.revision == 2
        assert c.artefact(job.id, "overlay.png").startswith(PNG)
        assert c.revision(job.id, 1)["revision"] == 1
        again = c.replay(job.id)
        assert again.id != job.id and again.replay_of == job.id


async def test_async_streams_abort_and_vehicle(console):
    async with AsyncClient(console.base, token=TOKEN) as c:
        v = await c.vehicle()
        assert v.simulated and v.connected
        job = await c.create_job("demo-direct-surface", localizer="replay")
        kinds = []
        async for ev in c.job_events(job.id):
            kinds.append(ev.kind)
            j = ev.job
            if j is not None and j.state == "awaiting_confirmation":
                break
        assert kinds[0] == "snapshot" and "stage" in kinds and "revision" in kinds
        job = await c.abort(job.id, "planner changed its mind")
        assert job.state == "aborted" and job.terminal
        assert (await c.wait_for(job.id, "aborted", 10)).state == "aborted"
        stream = c.vehicle_events()
        first = await stream.__anext__()
        await stream.aclose()
        assert first.kind == "vehicle" and first.data["simulated"] is True


def test_errors_carry_problem_details(console):
    with Client(console.base, token=TOKEN) as c:
        with pytest.raises(ApiProblem) as e:
            c.job("no-such-job")
        assert e.value.status == 404 and e.value.type == "not_found"
        with pytest.raises(ApiProblem) as e:
            c.create_job("demo-sample", localizer="click", config={"pixel": [99999, 1]})
        assert e.value.status == 422 and e.value.field == "localizer.config.pixel"
    with Client(console.base, token="wrong") as c, pytest.raises(ApiProblem) as e:
        c.create_job("demo-sample", localizer="replay")
    assert e.value.status == 401 and "bearer token is wrong" in e.value.detail
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with Client(f"http://127.0.0.1:{port}", token=TOKEN) as c, pytest.raises(ConsoleUnreachable):
        c.scenes()


def test_capture(console):
    paths = httpx.get(console.base + "/openapi.json", timeout=30).json()["paths"]
    if "/api/v1/scenes/capture" not in paths:
        pytest.skip("POST /api/v1/scenes/capture is not on this console yet (the camera's branch h2-cam)")
    with Client(console.base, token=TOKEN) as c:
        cap = c.capture(name="client-capture")
        assert cap.scene_id in {s.id for s in c.scenes()} and cap.scene.images["color"]
