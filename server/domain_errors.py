"""The console's refusals, in its own terms: the job engine, the scene library and the vehicle
link raise these and know no HTTP. The app maps each kind to a status and a problem-details body
in one place (server/errors.py: `problem_of`, installed as an exception handler in server/app.py).

Every message says what happened and what to do about it; `field`, `state` and `holder_job_id`
are what a client needs to act without parsing the message."""
from __future__ import annotations


class DomainError(Exception):
    code = "error"

    def __init__(self, detail: str, *, field: str | None = None, state: str | None = None,
                 holder_job_id: str | None = None):
        super().__init__(detail)
        self.detail, self.field, self.state, self.holder_job_id = detail, field, state, holder_job_id


class NotFound(DomainError):
    """No such job, scene, revision or artefact."""
    code = "not_found"


class Conflict(DomainError):
    """The request is well-formed but the job, scene or vehicle is not in a state that allows it;
    `state` is the job's state when a transition is refused."""
    code = "conflict"


class StaleRevision(Conflict):
    """A confirm naming a plan revision that is no longer the job's current one."""
    code = "stale_revision"


class PlanRefused(Conflict):
    """The vehicle layer refuses the plan before arming (fence, speed)."""
    code = "plan_refused"


class VehicleBusy(Conflict):
    """Another job holds the vehicle."""
    code = "vehicle_busy"

    def __init__(self, detail: str, *, holder_job_id: str, **kw):
        super().__init__(detail, holder_job_id=holder_job_id, **kw)


class NotConnected(Conflict):
    """No vehicle, or one whose telemetry is stale."""
    code = "not_connected"


class NoProfile(Conflict):
    """A vehicle that is not the simulated one, on a console started without a vehicle profile: it
    plans, but does not fly (the detail names the fix)."""
    code = "no_vehicle_profile"


class PositionQualityRefused(Conflict):
    """The vehicle's position estimate cannot support the profile's placement tolerance."""
    code = "position_quality"


class Unavailable(Conflict):
    """A part of the console that is not running (the 3D view)."""
    code = "unavailable"


class InvalidInput(DomainError):
    """A request value the console cannot use; `field` names it."""
    code = "invalid_input"


class InvalidScene(InvalidInput):
    """A stored scene that does not load."""
    code = "invalid_scene"


class IdempotencyMismatch(InvalidInput):
    """An Idempotency-Key reused with another request."""
    code = "idempotency_mismatch"


class TooLarge(DomainError):
    """An upload over the size limits."""
    code = "too_large"


class NoCamera(Conflict):
    """The vehicle profile names no camera, or the console holds none (not started yet)."""
    code = "no_camera"


class CameraUnreachable(DomainError):
    """The camera named by the profile gave no frame (its process is gone, the link timed out)."""
    code = "camera_unreachable"


class PoseRefused(InvalidInput):
    """The vehicle's pose stream cannot place the frame; `code` is the reason (pose_stale,
    outside_stream, estimator_reset)."""
    code = "pose_stale"

    def __init__(self, reason: str, detail: str):
        super().__init__(detail, field="pose")
        self.code = reason
