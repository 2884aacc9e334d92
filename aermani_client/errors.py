"""The client's exceptions. A refusal by the console carries its RFC 9457 problem details as the
API returned them (`problem.type`, `.detail`, `.field`, `.state`, `.holder_job_id`)."""
from __future__ import annotations

from typing import Any

from server.errors import Problem


class ClientError(Exception):
    """Base of everything the client raises."""


class ApiProblem(ClientError):
    """The console refused a request (4xx/5xx): `problem` is its problem-details body."""

    def __init__(self, problem: Problem, method: str, path: str):
        self.problem, self.method, self.path = problem, method, path
        where = f" ({problem.field})" if problem.field else ""
        super().__init__(f"{method} {path}: {problem.status} {problem.type}: {problem.detail}{where}")

    @property
    def status(self) -> int:
        return self.problem.status

    @property
    def type(self) -> str:
        return self.problem.type

    @property
    def detail(self) -> str:
        return self.problem.detail

    @property
    def field(self) -> str | None:
        return self.problem.field

    @property
    def state(self) -> str | None:
        return self.problem.state


class ConsoleUnreachable(ClientError):
    """Nothing answers at the console's URL (not started, wrong port, network)."""


class WaitTimeout(ClientError, TimeoutError):
    """wait_for gave up: the job did not reach the state in time (`job` is what it was last)."""

    def __init__(self, message: str, job: Any = None):
        super().__init__(message)
        self.job = job


def problem_from_response(status: int, reason: str, body: Any, text: str) -> Problem:
    """The response's problem details, or one made from what came back when it is not one."""
    if isinstance(body, dict) and {"type", "status", "detail"} <= body.keys():
        try:
            return Problem.model_validate({k: body.get(k) for k in Problem.model_fields if k in body}
                                          | {"title": body.get("title") or reason})
        except ValueError:
            pass
    return Problem(type="http_error", title=reason or "Error", status=status,
                   detail=(text or reason or f"HTTP {status}")[:300])
