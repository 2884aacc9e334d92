"""/api/v1/tasks: multi-step tasks (server/tasks.py): an ordered list of placements, each its own
job with its own confirm."""
from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Query, Response

from ..deps import Auth, TasksDep
from ..errors import responses
from ..schemas import Abort, Task, TaskCreate, TaskList

router = APIRouter(prefix="/tasks", tags=["tasks"])


@router.post("", response_model=Task, status_code=202, dependencies=Auth, responses=responses(401, 404, 409, 422),
             summary="Create a multi-step task (202: its first step starts; each step's job waits for its confirm)")
async def create_task(body: TaskCreate, response: Response, tasks: TasksDep) -> Any:
    task = await tasks.create(body.model_dump(mode="json"))
    response.headers["Location"] = f"/api/v1/tasks/{task['id']}"
    return tasks.public(task)


@router.get("", response_model=TaskList, responses=responses(422), summary="List tasks, newest first")
async def list_tasks(tasks: TasksDep, limit: Annotated[int, Query(ge=1, le=200)] = 20,
                     offset: Annotated[int, Query(ge=0, le=10**9)] = 0) -> Any:
    items, total = await tasks.list(limit, offset)
    return {"tasks": [tasks.public(t) for t in items], "total": total}


@router.get("/{task_id}", response_model=Task, responses=responses(404), summary="One task with its steps")
async def get_task(task_id: str, tasks: TasksDep) -> Any:
    return tasks.public(await tasks.get(task_id))


@router.post("/{task_id}/abort", response_model=Task, dependencies=Auth, responses=responses(401, 404, 409, 422),
             summary="Stop the task: its running step's job is aborted (a flight holds); later steps are skipped")
async def abort_task(task_id: str, tasks: TasksDep, body: Abort | None = None) -> Any:
    return tasks.public(await tasks.abort(task_id, (body or Abort()).reason))
