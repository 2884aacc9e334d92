"""The client's models: the console's own request and response schemas (server/schemas.py, the
source OpenAPI is generated from), re-exported so a planner needs one import. Nothing is
redeclared here; tests/client/test_contract.py checks every field the client reads against the
live console's OpenAPI, so a server change that breaks the client fails a test."""
from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from server.errors import Problem
from server.lifecycle import JobState
from server.schemas import (Abort, Confirm, ConfirmationRequest, Decline, Info, Job, JobCreate, JobList, JobOptions, LocalizerInfo, LocalizerList,
                            LocalizerSpec, Pixel, SceneDetail, SceneInfo, SceneList, Task, TaskCreate, TaskList, TaskStep,
                            TaskStepCreate, VehicleStatusOut)

__all__ = ["Abort", "Capture", "CaptureOut", "Confirm", "ConfirmationRequest", "Decline", "Info", "Job", "JobCreate", "JobList", "JobOptions",
           "JobState", "LocalizerInfo", "LocalizerList", "LocalizerSpec", "Pixel", "Problem", "SceneDetail",
           "SceneInfo", "SceneList", "Task", "TaskCreate", "TaskList", "TaskStep", "TaskStepCreate", "VehicleStatusOut", "TERMINAL", "FIELDS_READ"]

TERMINAL = frozenset({"done", "failed", "aborted", "interrupted"})   # a wait for these never hangs


class Capture(BaseModel):
    """POST /scenes/capture's body. The camera's route (branch h2-cam, its CaptureRequest) is not
    on this console yet: the fields the client sends are declared here and checked against the live
    OpenAPI once it is (tests/client/test_contract.py); then import the server's model instead."""
    model_config = ConfigDict(extra="forbid")
    name: str | None = Field(None, max_length=120, description="the scene's label")
    instruction: str | None = Field(None, max_length=500)
    start_job: dict[str, Any] | None = Field(None, description="also create a job on the capture: "
                                                               "{instruction?, localizer?, options?}")


class CaptureOut(BaseModel):
    """What a capture returns (the camera's CaptureOut): the new scene, and the job when one was started."""
    model_config = ConfigDict(extra="allow")
    scene: SceneDetail
    job: Job | None = None
    timings_ms: dict[str, float] = Field(default_factory=dict)

    @property
    def scene_id(self) -> str:
        return self.scene.id


# The response fields the client (and the MCP server built on it) reads by name, per OpenAPI
# component: the contract test fails when the live console stops documenting one of them.
FIELDS_READ: dict[str, tuple[str, ...]] = {
    "Job": ("id", "state", "terminal", "allowed_actions", "revision", "scene_id", "instruction", "status", "message",
            "stage", "stages", "pixel", "p_init_world", "p_star_world", "result", "execution", "history", "revisions",
            "confirmation_request", "declined"),
    "DeclineInfo": ("revision", "reason"),
    "ConfirmationRequestInfo": ("revision", "by", "note"),
    "SceneList": ("scenes",),
    "SceneInfo": ("id", "label", "instruction", "category", "has_edit", "has_object"),
    "SceneDetail": ("id", "images", "width", "height"),
    "VehicleStatusOut": ("connected", "simulated", "link_ok", "armed", "flight_mode", "p_body_world", "holder_job_id",
                         "ready", "can_fly", "fly_refusal", "profile"),
    "LocalizerList": ("localizers",),
    "LocalizerInfo": ("name", "kind", "configured", "description"),
    "Info": ("version", "demo"),
    "Task": ("id", "state", "current_step", "failed_step", "message", "steps"),
    "TaskStep": ("index", "instruction", "scene_id", "state", "job_id", "job_state", "message", "verification"),
    "Problem": ("type", "title", "status", "detail", "field", "state", "holder_job_id"),
}
