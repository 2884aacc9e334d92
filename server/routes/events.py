"""Server-sent event streams: one per job and one for the vehicle (SSE, not WebSocket: the page
only listens, and EventSource reconnects by itself with Last-Event-ID).

Job stream: first `snapshot` (the whole job), then live `state` (carries the whole job too),
`stage`, `revision`, `vehicle` (executor events while this job flies) and `abort_requested`.
Persisted events carry an `id`; a client reconnecting with Last-Event-ID gets what it missed,
then the snapshot. The stream ends after the job reaches done or aborted."""
from __future__ import annotations

from collections.abc import AsyncIterable
from typing import Annotated

from fastapi import APIRouter, Depends, Header
from fastapi.sse import EventSourceResponse, ServerSentEvent

from ..deps import EngineDep, HubDep, VehicleDep, get_engine
from ..hub import VEHICLE
from ..jobs import JobEngine
from ..lifecycle import FINAL_STATES

router = APIRouter(tags=["events"])


async def job_or_404(job_id: str, engine: Annotated[JobEngine, Depends(get_engine)]) -> dict:
    return await engine.get(job_id)


@router.get("/jobs/{job_id}/events", response_class=EventSourceResponse,
            responses={404: {"description": "no such job"}}, summary="The job's event stream (SSE)")
async def job_events(job_id: str, job: Annotated[dict, Depends(job_or_404)], engine: EngineDep,
                     hub: HubDep,
                     last_event_id: Annotated[str | None, Header(max_length=20)] = None) -> AsyncIterable[ServerSentEvent]:
    q = hub.subscribe(job_id)
    try:
        if last_event_id and last_event_id.isdigit():
            for ev in await engine.events_after(job_id, int(last_event_id)):
                yield ServerSentEvent(data=ev["data"], event=ev["kind"], id=str(ev["id"]))
        job = await engine.get(job_id)
        yield ServerSentEvent(data=engine.public(job), event="snapshot", retry=2000)
        if job["state"] in FINAL_STATES:
            return
        while True:
            ev = await q.get()
            if ev is None:
                return
            yield ServerSentEvent(data=ev["data"], event=ev["kind"], id=None if ev.get("id") is None else str(ev["id"]))
            if ev["kind"] == "state" and ev["data"].get("to") in FINAL_STATES:
                return
    finally:
        hub.unsubscribe(job_id, q)


@router.get("/vehicle/events", response_class=EventSourceResponse, summary="The vehicle's telemetry stream (SSE)")
async def vehicle_events(hub: HubDep, vehicle: VehicleDep) -> AsyncIterable[ServerSentEvent]:
    q = hub.subscribe(VEHICLE)
    try:
        yield ServerSentEvent(data=vehicle.status(), event="vehicle", retry=2000)
        while True:
            ev = await q.get()
            if ev is None:
                return
            yield ServerSentEvent(data=ev["data"], event=ev["kind"])
    finally:
        hub.unsubscribe(VEHICLE, q)
