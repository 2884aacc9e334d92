"""Typed errors and the status vocabulary shared by the pipeline, benchmark, API and UI."""
from __future__ import annotations

from enum import Enum


class Status(str, Enum):
    """Outcome of a stage or of a whole placement. One vocabulary everywhere."""

    OK = "ok"
    # localization
    NO_MARKER = "no_marker"
    AMBIGUOUS_MARKER = "ambiguous_marker"
    FAINT_MARKER = "faint_marker"
    SCENE_DISTORTED = "scene_distorted"
    OBJECT_HALLUCINATED = "object_hallucinated"
    MARKER_OUT_OF_VIEW = "marker_out_of_view"   # the edit was re-framed and its dot lies where it shows no input
    # model backends
    EDITOR_ERROR = "editor_error"
    EDITOR_BLOCKED = "editor_blocked"
    EDITOR_TIMEOUT = "editor_timeout"
    EDITOR_AUTH = "editor_auth"
    EDITOR_QUOTA = "editor_quota"
    EDITOR_MALFORMED = "editor_malformed"
    # grounding / refinement / planning
    NO_DEPTH = "no_depth"
    OFF_SURFACE = "off_surface"
    NO_COLLISION_FREE_POINT = "no_collision_free_point"
    PLAN_FAILED = "plan_failed"
    # object segmentation (pipeline/segment)
    NO_OBJECT = "no_object"                # nothing stands out of the support under the prompt
    AMBIGUOUS_OBJECT = "ambiguous_object"  # the prompt touches several objects equally
    BAD_PROMPT = "bad_prompt"              # the prompt cannot be used on this frame / by this backend
    SEGMENTER_ERROR = "segmenter_error"    # a segmentation backend (server, model) failed
    # input
    INVALID_INPUT = "invalid_input"

    def __str__(self) -> str:  # so f-strings and json print the plain value
        return self.value


# Which pipeline stage a failure status belongs to (the benchmark's stage-wise breakdown).
STAGE_OF_STATUS: dict[Status, str] = {
    Status.NO_MARKER: "localization",
    Status.AMBIGUOUS_MARKER: "localization",
    Status.FAINT_MARKER: "localization",
    Status.SCENE_DISTORTED: "localization",
    Status.OBJECT_HALLUCINATED: "localization",
    Status.MARKER_OUT_OF_VIEW: "localization",
    Status.EDITOR_ERROR: "localization",
    Status.EDITOR_BLOCKED: "localization",
    Status.EDITOR_TIMEOUT: "localization",
    Status.EDITOR_AUTH: "localization",
    Status.EDITOR_QUOTA: "localization",
    Status.EDITOR_MALFORMED: "localization",
    Status.NO_DEPTH: "grounding",
    Status.OFF_SURFACE: "refinement",
    Status.NO_COLLISION_FREE_POINT: "refinement",
    Status.PLAN_FAILED: "planning",
    Status.NO_OBJECT: "segmentation",
    Status.AMBIGUOUS_OBJECT: "segmentation",
    Status.BAD_PROMPT: "segmentation",
    Status.SEGMENTER_ERROR: "segmentation",
    Status.INVALID_INPUT: "input",
}


class AermaniError(Exception):
    """Base of every error this project raises on purpose. `status` maps it to the vocabulary."""

    status: Status = Status.INVALID_INPUT

    def __init__(self, message: str, *, status: Status | None = None):
        super().__init__(message)
        if status is not None:
            self.status = status

    @property
    def message(self) -> str:
        return str(self)


class InputError(AermaniError, ValueError):
    """Bad input data. `field` names the offending field (e.g. 'scene.depth')."""

    status = Status.INVALID_INPUT

    def __init__(self, field: str, problem: str):
        self.field = field
        self.problem = problem
        super().__init__(f"{field}: {problem}")


class StageFailure(AermaniError):
    """A stage ran on valid input but could not produce a result (no depth, no free point...)."""

    def __init__(self, status: Status, message: str):
        super().__init__(message, status=status)
