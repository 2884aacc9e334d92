"""`aermani-place mcp`: the console's placements as Model Context Protocol tools for an agent,
over aermani_client. The operator's confirm is kept: `request_confirmation` asks the operator
(the page shows who asks and why) and returns what they did - confirmed (the flight started),
declined, or nothing before the timeout. Only `--allow-agent-confirm`, and only while the
console's vehicle is the simulated one, adds `confirm_placement`, which flies without a person.

Tools carry MCP annotations (readOnlyHint / destructiveHint / idempotentHint); the job's images
are resources: aermani://jobs/{job_id}/scene.png, edit.png (the model's edit with its marker),
overlay.png (the detected point drawn on it)."""
from __future__ import annotations

import asyncio
from typing import Any

from mcp.server.mcpserver import MCPServer
from mcp.server.mcpserver.exceptions import ResourceError, ToolError
from mcp_types import ToolAnnotations

from .client import AsyncClient
from .errors import ApiProblem, ClientError
from .models import Job
from .summaries import job_summary

READ = ToolAnnotations(readOnlyHint=True, destructiveHint=False, openWorldHint=False)
ADD = ToolAnnotations(readOnlyHint=False, destructiveHint=False, idempotentHint=False, openWorldHint=False)
ASK = ToolAnnotations(readOnlyHint=False, destructiveHint=False, idempotentHint=True, openWorldHint=True)
FLY = ToolAnnotations(readOnlyHint=False, destructiveHint=True, idempotentHint=True, openWorldHint=True)
STOP = ToolAnnotations(readOnlyHint=False, destructiveHint=True, idempotentHint=True, openWorldHint=True)

INSTRUCTIONS = (
    "Places objects with a drone's gripper through the AERMANI-PLACE operator console. Flow: list_scenes (or "
    "capture_scene), create_placement, get_job (read the plan: P*, refinement, release point; look at "
    "aermani://jobs/<id>/overlay.png), override_point if the point is wrong, then request_confirmation: the "
    "human operator confirms or declines in the console; nothing flies without them. abort stops anything.")
AGENT_CONFIRM_REFUSED = ("--allow-agent-confirm works only while the console's vehicle is the simulated one "
                         "(`aermani-place serve --demo`): {why}. Start without --allow-agent-confirm: the operator "
                         "confirms in the page (request_confirmation)")


def _tool_error(e: ClientError) -> ToolError:
    if isinstance(e, ApiProblem):
        where = f" (field {e.field})" if e.field else ""
        state = f" [job state: {e.state}]" if e.state else ""
        return ToolError(f"{e.type}: {e.detail}{where}{state}")
    return ToolError(str(e))


async def decision(c: AsyncClient, job_id: str, revision: int, timeout_s: float) -> tuple[str, Job | None]:
    """What became of revision `revision` of the job: confirmed (its flight started), declined,
    superseded (a new revision), aborted / failed / interrupted, or timed out."""
    async def follow() -> tuple[str, Job | None]:
        async for ev in c.job_events(job_id):
            job = ev.job
            if job is None:
                continue
            ex = job.execution.model_dump(mode="json") if job.execution is not None else {}
            if ex.get("revision") == revision:
                return "confirmed", job
            if job.declined is not None and job.declined.revision == revision:
                return "declined", job
            if job.revision != revision:
                return "superseded", job
            if job.state in ("aborted", "failed", "interrupted", "done"):
                return str(job.state), job
        return "ended", None
    try:
        return await asyncio.wait_for(follow(), timeout_s)
    except asyncio.TimeoutError:
        return "timed out", None


def build_server(console_url: str, token: str | None, allow_agent_confirm: bool = False,
                 agent_name: str = "MCP agent", confirm_timeout_s: float = 300.0) -> MCPServer:
    c = AsyncClient(console_url, token=token)
    mcp = MCPServer("aermani-place", instructions=INSTRUCTIONS, log_level="WARNING")
    _add_planning_tools(mcp, c)
    _add_flight_tools(mcp, c, allow_agent_confirm, agent_name, confirm_timeout_s)
    _add_image_resources(mcp, c)
    return mcp


async def _call(coro):
    """A client call whose typed error becomes the tool error the agent reads."""
    try:
        return await coro
    except ClientError as e:
        raise _tool_error(e) from None


def _add_planning_tools(mcp: MCPServer, c: AsyncClient) -> None:
    """Scenes and plans: nothing here flies."""

    @mcp.tool(annotations=READ)
    async def list_scenes() -> list[dict[str, Any]]:
        """The console's scene library: id, label, stored instruction, whether a stored model edit exists
        (localizer `replay` works offline) and whether the held object was captured."""
        return [{"scene_id": s.id, "label": s.label, "instruction": s.instruction, "has_edit": s.has_edit,
                 "has_object": s.has_object} for s in await _call(c.scenes())]

    @mcp.tool(annotations=ADD)
    async def capture_scene(name: str | None = None) -> dict[str, Any]:
        """Capture a new scene with the vehicle's camera (colour, depth, pose); returns its scene_id."""
        return {"scene_id": (await capture(name)).scene_id}

    async def capture(name: str | None):
        try:
            return await c.capture(name=name)
        except ApiProblem as e:
            if e.status in (404, 405) and e.type in ("not_found", "method_not_allowed"):
                raise ToolError("capture not available on this console (no camera route): give scene_id from "
                                "list_scenes") from None
            raise _tool_error(e) from None

    @mcp.tool(annotations=ADD)
    async def create_placement(instruction: str, scene_id: str | None = None, localizer: str = "replay",
                               pixel_u: float | None = None, pixel_v: float | None = None,
                               wait_s: float = 90.0) -> dict[str, Any]:
        """Plan a placement: "place the battery in the red bin" on scene_id (no scene_id: capture one now).
        localizer: `replay` (the scene's stored edit), a model name, or `click` with pixel_u/pixel_v (the
        point on the scene image). Waits up to wait_s for the plan and returns the job (read it with get_job).
        Nothing flies: that needs the operator's confirm (request_confirmation)."""
        if scene_id is None:
            scene_id = (await capture(None)).scene_id
        config = {"pixel": [pixel_u, pixel_v]} if pixel_u is not None and pixel_v is not None else {}
        job = await _call(c.create_job(scene_id, instruction, localizer, config))
        if job.state == "localizing":
            job = await _call(c.wait_for(job.id, {"awaiting_confirmation", "created"}, wait_s))
        return job_summary(job)

    @mcp.tool(annotations=READ)
    async def get_job(job_id: str) -> dict[str, Any]:
        """A job: state, allowed actions, plan revision, the plan (P*, how far refinement moved it and why,
        release point, approach height, duration), why it failed, the flight's outcome, the operator's answer,
        and its images as resources (scene, edit with the marker, overlay)."""
        return job_summary(await _call(c.job(job_id)))

    @mcp.tool(annotations=ADD)
    async def override_point(job_id: str, pixel_u: float, pixel_v: float) -> dict[str, Any]:
        """Plan again from this point (u right, v down, pixels on the scene image): a new plan revision,
        which needs its own confirm. Also rescues a failed localization."""
        return job_summary(await _call(c.override(job_id, (pixel_u, pixel_v))))


def _add_flight_tools(mcp: MCPServer, c: AsyncClient, allow_agent_confirm: bool, agent_name: str,
                      confirm_timeout_s: float) -> None:
    """The operator's confirm asked for and awaited, following, stopping; the agent's own confirm
    only when the server was started to allow it."""
    confirm_note = "" if not allow_agent_confirm else (
        " (This server may also confirm by itself with confirm_placement, on the simulated vehicle only.)")

    @mcp.tool(annotations=ASK, description=(
        "Ask the human operator to confirm this plan revision (default: the current one) in the console. "
        "Returns when they confirmed (outcome `confirmed`: the flight started; follow it with wait_for_job), "
        "declined it (`declined`), re-planned (`superseded`), or after timeout_s (`timed out`: nothing flies "
        "unless they confirm later). note: what the operator should know." + confirm_note))
    async def request_confirmation(job_id: str, plan_revision: int | None = None, note: str = "",
                                   timeout_s: float = confirm_timeout_s) -> dict[str, Any]:
        job = await _call(c.job(job_id))
        rev = plan_revision or job.revision
        job = await _call(c.request_confirmation(job_id, rev, by=agent_name, note=note))
        outcome, seen = await decision(c, job_id, rev, min(max(timeout_s, 1.0), 3600.0))
        job = await _call(c.job(job_id))
        return {"outcome": outcome, "flying": outcome == "confirmed" and job.state == "executing",
                "job": job_summary(seen if seen is not None and outcome == "confirmed" else job)}

    @mcp.tool(annotations=READ)
    async def wait_for_job(job_id: str, timeout_s: float = 120.0) -> dict[str, Any]:
        """Follow a job until it ends (done, failed, aborted, interrupted) or timeout_s; returns it."""
        try:
            job = await c.wait_for(job_id, {"done"}, timeout_s)
        except ClientError as e:
            job = getattr(e, "job", None)
            if job is None:
                raise _tool_error(e) from None
        return job_summary(job)

    @mcp.tool(annotations=STOP)
    async def abort(job_id: str, reason: str = "aborted by the agent") -> dict[str, Any]:
        """Stop the job: cancels its localization, drops its plan, or aborts its flight (the vehicle holds)."""
        return job_summary(await _call(c.abort(job_id, reason)))

    @mcp.tool(annotations=READ)
    async def vehicle_status() -> dict[str, Any]:
        """The vehicle: connected, simulated, armed, flight mode, position (world, m), which job flies it,
        whether it can fly and why not."""
        v = await _call(c.vehicle())
        return {k: getattr(v, k) for k in ("connected", "simulated", "link_ok", "armed", "flight_mode", "landed_state",
                                           "p_body_world", "holder_job_id", "ready", "can_fly", "fly_refusal")}

    if allow_agent_confirm:
        @mcp.tool(annotations=FLY, description=(
            "Fly this plan revision WITHOUT the operator: allowed only because this server was started with "
            "--allow-agent-confirm, and only while the console's vehicle is the simulated one (refused otherwise). "
            "Prefer request_confirmation."))
        async def confirm_placement(job_id: str, plan_revision: int) -> dict[str, Any]:
            v = await _call(c.vehicle())
            if not v.simulated:
                raise ToolError(AGENT_CONFIRM_REFUSED.format(why="the console's vehicle is not simulated now"))
            return job_summary(await _call(c.confirm(job_id, plan_revision)))


def _add_image_resources(mcp: MCPServer, c: AsyncClient) -> None:
    """The job's scene, the model's edit and the detected point as image resources."""

    async def image(job_id: str, name: str) -> bytes:
        try:
            if name == "scene":
                return await c.scene_image((await c.job(job_id)).scene_id, "color")
            return await c.artefact(job_id, "edited.png" if name == "edit" else "overlay.png")
        except ClientError as e:
            raise ResourceError(f"{name} image of job {job_id}: {e}") from None

    @mcp.resource("aermani://jobs/{job_id}/scene.png", mime_type="image/png", description="the job's scene image")
    async def scene_png(job_id: str) -> bytes:
        return await image(job_id, "scene")

    @mcp.resource("aermani://jobs/{job_id}/edit.png", mime_type="image/png",
                  description="the image-editing model's edit with its marker (the dot it drew)")
    async def edit_png(job_id: str) -> bytes:
        return await image(job_id, "edit")

    @mcp.resource("aermani://jobs/{job_id}/overlay.png", mime_type="image/png",
                  description="the detected placement point drawn on the edit (or the scene image)")
    async def overlay_png(job_id: str) -> bytes:
        return await image(job_id, "overlay")


def serve_http(mcp: MCPServer, host: str, port: int, token: str) -> None:
    """Streamable HTTP at /mcp, every request with `Authorization: Bearer <token>`: this server
    holds the console's operator token, so an open endpoint would hand it to any local process."""
    import secrets

    import uvicorn
    app = mcp.streamable_http_app(host=host)
    want = f"Bearer {token}".encode()

    async def guarded(scope, receive, send):
        if scope["type"] == "http":
            got = dict(scope.get("headers") or []).get(b"authorization", b"")
            if not secrets.compare_digest(got, want):
                body = b'{"error": "send Authorization: Bearer <the token aermani-place mcp printed or AERMANI_MCP_TOKEN>"}'
                await send({"type": "http.response.start", "status": 401,
                            "headers": [(b"content-type", b"application/json"), (b"www-authenticate", b"Bearer")]})
                await send({"type": "http.response.body", "body": body})
                return
        await app(scope, receive, send)

    uvicorn.run(guarded, host=host, port=port, log_level="warning")
