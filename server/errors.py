"""API errors: one JSON shape for every refusal (RFC 9457 problem details plus the field or the
job state a client needs to act on).

`ApiError` is for what only HTTP knows (a missing token, an unknown path); the console's own
refusals are `server.domain_errors` and become problem details here, in `problem_of`, the one
place that knows which kind is which status."""
from __future__ import annotations

from typing import Any

from pydantic import BaseModel

from . import domain_errors as de


class Problem(BaseModel):
    type: str                      # machine-readable code: not_found, invalid_input, conflict, stale_revision, ...
    title: str
    status: int
    detail: str                    # what happened and what to do about it, in words
    field: str | None = None       # the offending request field, when one is to blame
    state: str | None = None       # the job's current state, on a refused transition
    holder_job_id: str | None = None


class ApiError(Exception):
    def __init__(self, status: int, code: str, detail: str, *, field: str | None = None,
                 state: str | None = None, holder_job_id: str | None = None, headers: dict | None = None):
        super().__init__(detail)
        self.status, self.code, self.detail = status, code, detail
        self.field, self.state, self.holder_job_id, self.headers = field, state, holder_job_id, headers

    def problem(self) -> dict[str, Any]:
        return Problem(type=self.code, title=TITLES.get(self.status, "Error"), status=self.status, detail=self.detail,
                       field=self.field, state=self.state, holder_job_id=self.holder_job_id).model_dump(exclude_none=True)


TITLES = {400: "Bad request", 401: "Unauthorized", 404: "Not found", 405: "Method not allowed", 409: "Conflict",
          413: "Payload too large", 415: "Unsupported media type", 422: "Invalid input", 500: "Internal error",
          503: "Unavailable"}


# the most specific kind first: a StaleRevision is a Conflict
STATUS_OF: tuple[tuple[type[de.DomainError], int], ...] = (
    (de.NotFound, 404), (de.Conflict, 409), (de.InvalidInput, 422), (de.TooLarge, 413),
    (de.CameraUnreachable, 503))


def problem_of(e: de.DomainError) -> tuple[int, dict[str, Any]]:
    """(status, problem body) for a domain error."""
    status = next((st for kind, st in STATUS_OF if isinstance(e, kind)), 500)
    body = Problem(type=e.code, title=TITLES.get(status, "Error"), status=status, detail=e.detail, field=e.field,
                   state=e.state, holder_job_id=e.holder_job_id).model_dump(exclude_none=True)
    return status, body


def responses(*codes: int) -> dict[int, dict]:
    """OpenAPI `responses=` for the error statuses a route can return."""
    return {c: {"model": Problem, "description": TITLES.get(c, "Error")} for c in codes}
