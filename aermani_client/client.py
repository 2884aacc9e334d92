"""A typed client for the console's REST API (docs/api.md), sync (`Client`) and async
(`AsyncClient`) over httpx: the same calls, the console's own pydantic models, problem details as
exceptions, and the SSE streams as iterators.

    from aermani_client import Client
    with Client("http://127.0.0.1:8000", token="...") as c:
        job = c.create_job("demo-sample", localizer="replay")
        job = c.wait_for(job.id, "awaiting_confirmation")
        ...                                   # the operator confirms in the page, or:
        c.confirm(job.id, job.revision)

Every call is described once (`_Api`); the two clients differ only in how they send it.
"""
from __future__ import annotations

import asyncio
import json
import os
import time
from collections.abc import AsyncIterator, Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any
from urllib.parse import urlsplit

import httpx

from .errors import ApiProblem, ConsoleUnreachable, WaitTimeout, problem_from_response
from .models import (TERMINAL, Abort, Capture, CaptureOut, Confirm, ConfirmationRequest, Decline, Info, Job, JobCreate, JobList, JobOptions,
                     LocalizerInfo, LocalizerList, LocalizerSpec, Pixel, SceneDetail, SceneInfo, SceneList, Task,
                     TaskCreate, TaskList, TaskStepCreate, VehicleStatusOut)

API = "/api/v1"
SSE_READ_S = 30.0   # the console sends a keep-alive every 15 s: a silent stream is a dead one


@dataclass
class Event:
    """One server-sent event: `kind` (snapshot, state, stage, revision, vehicle, ...), its data, its id."""
    kind: str
    data: dict[str, Any]
    id: str | None = None

    @property
    def job(self) -> Job | None:
        """The whole job a `snapshot`, `state` or `confirmation` event carries."""
        if self.kind == "snapshot":
            return Job.model_validate(self.data)
        if self.kind in ("state", "confirmation") and isinstance(self.data.get("job"), dict):
            return Job.model_validate(self.data["job"])
        return None


@dataclass
class _SSE:
    """Lines of a text/event-stream in, events out."""
    kind: str = "message"
    data: list[str] = field(default_factory=list)
    id: str | None = None

    def feed(self, line: str) -> Event | None:
        if line == "":
            ev = Event(self.kind, json.loads("\n".join(self.data)), self.id) if self.data else None
            self.kind, self.data, self.id = "message", [], None
            return ev
        if line.startswith(":"):
            return None        # keep-alive comment
        name, _, value = line.partition(":")
        value = value[1:] if value.startswith(" ") else value
        if name == "event":
            self.kind = value
        elif name == "data":
            self.data.append(value)
        elif name == "id":
            self.id = value
        return None


@dataclass
class _Req:
    method: str
    path: str
    model: Any = None            # a pydantic model, bytes, dict, or None
    json: Any = None
    params: dict[str, Any] | None = None
    headers: dict[str, str] | None = None
    pick: str | None = None      # return this field of the parsed model


def _states(states: str | Iterable[str]) -> frozenset[str]:
    return frozenset([states] if isinstance(states, str) else [str(s) for s in states])


def _split_url(url: str, token: str | None) -> tuple[str, str | None]:
    """'http://host:8000/#token=...' (the URL `serve` prints) -> base URL and token."""
    parts = urlsplit(url)
    frag = dict(p.split("=", 1) for p in parts.fragment.split("&") if "=" in p)
    base = f"{parts.scheme}://{parts.netloc}{parts.path.rstrip('/')}"
    return base, token or frag.get("token") or os.environ.get("AERMANI_SERVE_TOKEN")


def _localizer(localizer: str | LocalizerSpec | dict, config: dict | None) -> LocalizerSpec:
    if isinstance(localizer, LocalizerSpec):
        return localizer
    if isinstance(localizer, dict):
        return LocalizerSpec.model_validate(localizer)
    return LocalizerSpec(name=localizer, config=config or {})


class _Api:
    """Every REST call once; `_send` (sync or async) performs it."""

    def _send(self, req: _Req):  # pragma: no cover - the clients implement it
        raise NotImplementedError

    @staticmethod
    def _parse(req: _Req, r: httpx.Response):
        if r.status_code >= 400:
            try:
                body = r.json()
            except ValueError:
                body = None
            raise ApiProblem(problem_from_response(r.status_code, r.reason_phrase, body, r.text), req.method, req.path)
        if req.model is bytes:
            return r.content
        if req.model is None:
            return None
        doc = r.json()
        if req.model is dict:
            return doc
        out = req.model.model_validate(doc)
        return getattr(out, req.pick) if req.pick else out

    # -- console, scenes
    def info(self) -> Info:
        return self._send(_Req("GET", "/info", Info))

    def localizers(self) -> list[LocalizerInfo]:
        return self._send(_Req("GET", "/localizers", LocalizerList, pick="localizers"))

    def scenes(self) -> list[SceneInfo]:
        return self._send(_Req("GET", "/scenes", SceneList, pick="scenes"))

    def scene(self, scene_id: str) -> SceneDetail:
        return self._send(_Req("GET", f"/scenes/{scene_id}", SceneDetail))

    def scene_image(self, scene_id: str, name: str = "color") -> bytes:
        """PNG bytes of color, depth, edited, object_color, ... (see SceneDetail.images)."""
        return self._send(_Req("GET", f"/scenes/{scene_id}/images/{name}.png", bytes))

    def capture(self, name: str | None = None, instruction: str | None = None,
                start_job: dict | None = None) -> CaptureOut:
        """A new scene from the vehicle's camera (POST /scenes/capture); `.scene_id` names it."""
        body = Capture(name=name, instruction=instruction, start_job=start_job).model_dump(exclude_none=True)
        return self._send(_Req("POST", "/scenes/capture", CaptureOut, json=body))

    # -- jobs
    def create_job(self, scene_id: str, instruction: str | None = None, localizer: str | LocalizerSpec | dict = "click",
                   config: dict | None = None, options: JobOptions | dict | None = None,
                   idempotency_key: str | None = None) -> Job:
        """A placement job (202: it runs). `localizer`: a name (`replay`, `click`, a model) with its `config`."""
        opts = options if isinstance(options, JobOptions) else JobOptions.model_validate(options or {})
        body = JobCreate(scene_id=scene_id, instruction=instruction, localizer=_localizer(localizer, config), options=opts)
        return self._send(_Req("POST", "/jobs", Job, json=body.model_dump(mode="json", exclude_none=True),
                               headers={"Idempotency-Key": idempotency_key} if idempotency_key else None))

    def job(self, job_id: str) -> Job:
        return self._send(_Req("GET", f"/jobs/{job_id}", Job))

    def jobs(self, state: str | Iterable[str] | None = None, limit: int = 50, offset: int = 0) -> JobList:
        params: dict[str, Any] = {"limit": limit, "offset": offset}
        if state is not None:
            params["state"] = sorted(_states(state))
        return self._send(_Req("GET", "/jobs", JobList, params=params))

    def override(self, job_id: str, pixel: tuple[float, float] | list[float], via: str = "api") -> Job:
        """Plan again from this pixel (u, v): a new revision that needs its own confirm."""
        body = Pixel(pixel=tuple(pixel), via=via).model_dump(mode="json")
        return self._send(_Req("POST", f"/jobs/{job_id}/override", Job, json=body))

    def confirm(self, job_id: str, plan_revision: int) -> Job:
        """Fly this plan revision (the operator's act: a planner calls it only where a person allowed it)."""
        return self._send(_Req("POST", f"/jobs/{job_id}/confirm", Job,
                               json=Confirm(plan_revision=plan_revision).model_dump()))

    def request_confirmation(self, job_id: str, plan_revision: int, by: str = "planner", note: str = "") -> Job:
        """Ask the operator to confirm this revision (the page shows who asks and why); flies nothing."""
        body = ConfirmationRequest(plan_revision=plan_revision, by=by, note=note).model_dump()
        return self._send(_Req("POST", f"/jobs/{job_id}/request-confirmation", Job, json=body))

    def decline(self, job_id: str, plan_revision: int, reason: str = "declined by the operator") -> Job:
        """The operator's no to this revision (the page's Decline): recorded; the job stays open."""
        body = Decline(plan_revision=plan_revision, reason=reason).model_dump()
        return self._send(_Req("POST", f"/jobs/{job_id}/decline", Job, json=body))

    def abort(self, job_id: str, reason: str = "planner abort") -> Job:
        return self._send(_Req("POST", f"/jobs/{job_id}/abort", Job, json=Abort(reason=reason).model_dump()))

    def replay(self, job_id: str) -> Job:
        return self._send(_Req("POST", f"/jobs/{job_id}/replay", Job))

    def revision(self, job_id: str, revision: int) -> dict[str, Any]:
        return self._send(_Req("GET", f"/jobs/{job_id}/revisions/{revision}", dict))

    def artefact(self, job_id: str, name: str, revision: int | None = None) -> bytes:
        """edited.png, overlay.png, trajectory.json, height.svg, flight.json, ... as bytes."""
        return self._send(_Req("GET", f"/jobs/{job_id}/artefacts/{name}", bytes,
                               params={"revision": revision} if revision else None))

    # -- multi-step tasks
    def create_task(self, steps: list[TaskStepCreate | dict], name: str | None = None) -> Task:
        """An ordered list of placements ({instruction, object?, scene_id?, localizer?, options?}); each
        step's job waits for its own confirm."""
        body = TaskCreate(name=name, steps=[s if isinstance(s, TaskStepCreate) else TaskStepCreate.model_validate(s)
                                            for s in steps])
        return self._send(_Req("POST", "/tasks", Task, json=body.model_dump(mode="json", exclude_none=True)))

    def task(self, task_id: str) -> Task:
        return self._send(_Req("GET", f"/tasks/{task_id}", Task))

    def tasks(self, limit: int = 20, offset: int = 0) -> TaskList:
        return self._send(_Req("GET", "/tasks", TaskList, params={"limit": limit, "offset": offset}))

    def abort_task(self, task_id: str, reason: str = "planner abort") -> Task:
        return self._send(_Req("POST", f"/tasks/{task_id}/abort", Task, json=Abort(reason=reason).model_dump()))

    # -- vehicle
    def vehicle(self) -> VehicleStatusOut:
        return self._send(_Req("GET", "/vehicle", VehicleStatusOut))


def _headers(token: str | None) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"} if token else {}


class Client(_Api):
    """Blocking client. `url` is the console's base URL (or the printed URL with #token=...)."""

    def __init__(self, url: str = "http://127.0.0.1:8000", token: str | None = None, timeout_s: float = 30.0,
                 transport: httpx.BaseTransport | None = None):
        self.base, self.token = _split_url(url, token)
        self.http = httpx.Client(base_url=self.base + API, headers=_headers(self.token), timeout=timeout_s,
                                 transport=transport)

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self.http.close()

    def _send(self, req: _Req):
        try:
            r = self.http.request(req.method, req.path, json=req.json, params=req.params, headers=req.headers)
        except httpx.TransportError as e:
            raise ConsoleUnreachable(f"no answer from the console at {self.base} ({type(e).__name__}: {e}); "
                                     "is `aermani-place serve` running there?") from None
        return self._parse(req, r)

    def _events(self, path: str, headers: dict | None = None) -> Iterator[Event]:
        sse = _SSE()
        try:
            with self.http.stream("GET", path, headers=headers, timeout=httpx.Timeout(30.0, read=SSE_READ_S)) as r:
                if r.status_code >= 400:
                    r.read()
                    self._parse(_Req("GET", path), r)
                for line in r.iter_lines():
                    ev = sse.feed(line)
                    if ev is not None:
                        yield ev
        except httpx.TransportError as e:
            raise ConsoleUnreachable(f"the event stream {path} broke ({type(e).__name__}: {e})") from None

    def job_events(self, job_id: str, last_event_id: str | None = None) -> Iterator[Event]:
        """The job's SSE stream: `snapshot` first, then live events; ends after done or aborted."""
        return self._events(f"/jobs/{job_id}/events", {"Last-Event-ID": last_event_id} if last_event_id else None)

    def vehicle_events(self) -> Iterator[Event]:
        return self._events("/vehicle/events")

    def wait_for(self, job_id: str, states: str | Iterable[str], timeout_s: float = 120.0,
                 or_states: Iterable[str] = TERMINAL, on_event: Callable[[Event], Any] | None = None) -> Job:
        """Follow the job's stream until it is in one of `states` (or of `or_states`: by default the
        ends it cannot leave by itself, so a failed job returns instead of hanging); check `.state`.
        `on_event` sees every event on the way. WaitTimeout after timeout_s."""
        want = _states(states) | _states(or_states)
        t_end = time.monotonic() + timeout_s
        try:
            for ev in self.job_events(job_id):
                if on_event is not None:
                    on_event(ev)
                job = ev.job
                if job is not None and job.state in want:
                    return job
                if time.monotonic() > t_end:
                    break
        except httpx.ReadTimeout:
            pass
        job = self.job(job_id)
        if job.state in want:
            return job
        raise WaitTimeout(f"job {job_id} is {job.state}, not {sorted(_states(states))}, after {timeout_s:.0f} s", job)


class AsyncClient(_Api):
    """The same calls as `Client`, awaited (`await c.job(id)`); the streams are async iterators."""

    def __init__(self, url: str = "http://127.0.0.1:8000", token: str | None = None, timeout_s: float = 30.0,
                 transport: httpx.AsyncBaseTransport | None = None):
        self.base, self.token = _split_url(url, token)
        self.http = httpx.AsyncClient(base_url=self.base + API, headers=_headers(self.token), timeout=timeout_s,
                                      transport=transport)

    async def __aenter__(self) -> AsyncClient:
        return self

    async def __aexit__(self, *exc) -> None:
        await self.aclose()

    async def aclose(self) -> None:
        await self.http.aclose()

    async def _send(self, req: _Req):
        try:
            r = await self.http.request(req.method, req.path, json=req.json, params=req.params, headers=req.headers)
        except httpx.TransportError as e:
            raise ConsoleUnreachable(f"no answer from the console at {self.base} ({type(e).__name__}: {e}); "
                                     "is `aermani-place serve` running there?") from None
        return self._parse(req, r)

    async def _events(self, path: str, headers: dict | None = None) -> AsyncIterator[Event]:
        sse = _SSE()
        try:
            async with self.http.stream("GET", path, headers=headers,
                                        timeout=httpx.Timeout(30.0, read=SSE_READ_S)) as r:
                if r.status_code >= 400:
                    await r.aread()
                    self._parse(_Req("GET", path), r)
                async for line in r.aiter_lines():
                    ev = sse.feed(line)
                    if ev is not None:
                        yield ev
        except httpx.TransportError as e:
            raise ConsoleUnreachable(f"the event stream {path} broke ({type(e).__name__}: {e})") from None

    def job_events(self, job_id: str, last_event_id: str | None = None) -> AsyncIterator[Event]:
        """The job's SSE stream as an async iterator (`async for ev in c.job_events(id)`)."""
        return self._events(f"/jobs/{job_id}/events", {"Last-Event-ID": last_event_id} if last_event_id else None)

    def vehicle_events(self) -> AsyncIterator[Event]:
        return self._events("/vehicle/events")

    async def wait_for(self, job_id: str, states: str | Iterable[str], timeout_s: float = 120.0,
                       or_states: Iterable[str] = TERMINAL, on_event: Callable[[Event], Any] | None = None) -> Job:
        """As Client.wait_for, awaited."""
        want = _states(states) | _states(or_states)

        async def follow() -> Job | None:
            async for ev in self.job_events(job_id):
                if on_event is not None:
                    on_event(ev)
                job = ev.job
                if job is not None and job.state in want:
                    return job
            return None

        try:
            job = await asyncio.wait_for(follow(), timeout_s)
        except (asyncio.TimeoutError, httpx.ReadTimeout):
            job = None
        job = job or await self.job(job_id)
        if job.state in want:
            return job
        raise WaitTimeout(f"job {job_id} is {job.state}, not {sorted(_states(states))}, after {timeout_s:.0f} s", job)
