"""Between a plan and its confirm: a planner (an agent through `aermani-place mcp`) asks the
operator to confirm a revision, and the operator may decline it in the page. Neither moves the
job (it stays awaiting_confirmation, so a new revision or a later confirm still works); both are
recorded on the job and sent on its stream as a `confirmation` event, so the page and the asking
planner see them at once. Confirm itself stays the engine's (server/jobs.py)."""
from __future__ import annotations

import time
from typing import Any

from .domain_errors import Conflict, StaleRevision
from .lifecycle import JobState


def _check(job: dict[str, Any], plan_revision: int, what: str) -> None:
    if job["state"] != JobState.AWAITING_CONFIRMATION:
        raise Conflict(f"cannot {what} a job that is {job['state']}: only a plan awaiting confirmation",
                       state=job["state"])
    if plan_revision != job["revision"]:
        raise StaleRevision(f"plan revision {plan_revision} is not the current one ({job['revision']}): "
                            "reload the job", state=job["state"])


async def _record(engine, job_id: str, plan_revision: int, what: str, field: str, value: dict[str, Any]) -> dict:
    async with engine._lock(job_id):
        job = await engine.get(job_id)
        _check(job, plan_revision, what)
        job = await engine.store.update_doc(job_id, {field: value})
        await engine.emit(job_id, "confirmation", {"event": field, field: value, "job": engine.public(job)})
        return job


async def request_confirmation(engine, job_id: str, plan_revision: int, by: str, note: str) -> dict:
    """Record that `by` (a planner) asks the operator to confirm this revision; the page shows it."""
    return await _record(engine, job_id, plan_revision, "ask to confirm", "confirmation_request",
                         {"revision": plan_revision, "by": by, "note": note, "t": time.time()})


async def decline(engine, job_id: str, plan_revision: int, reason: str) -> dict:
    """The operator says no to this revision: recorded; nothing is flown; the job stays open."""
    return await _record(engine, job_id, plan_revision, "decline", "declined",
                         {"revision": plan_revision, "reason": reason, "t": time.time()})
