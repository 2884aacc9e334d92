"""Request and response models of the REST API (what OpenAPI documents)."""
from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from .lifecycle import JobState

PixelCoord = Annotated[float, Field(ge=-1e6, le=1e6, allow_inf_nan=False)]
Side = Annotated[float, Field(ge=0.005, le=1.0, allow_inf_nan=False)]


class StrictModel(BaseModel):
    model_config = ConfigDict(extra="forbid")


# ---------------------------------------------------------------------------------------------- scenes
class RecordingRef(BaseModel):
    path: str = Field(description="the recording the console plays (`serve --camera-recording`)")
    kind: str = Field(description="ros1, ros2, mcap or tum")
    at_s: float = Field(description="the frame's time: seconds after the recording's first colour frame")
    t_s: float = Field(description="the frame's stamp on the recording's clock (s)")
    pose_frame: str | None = Field(None, description="camera: the recording's T_world_cam as it stands; body: its "
                                                     "body pose x the profile's T_body_cam")
    skew_ms: float | None = Field(None, description="depth stamp - colour stamp")
    topics: dict[str, str] | None = Field(None, description="role -> the topic or file each was read from")


class SceneInfo(BaseModel):
    id: str
    label: str
    instruction: str
    category: str | None = None
    note: str | None = None
    width: int | None = None
    height: int | None = None
    has_edit: bool = Field(description="a stored edit exists (edited.png): the `replay` localizer works offline")
    has_object: bool
    has_object_mask: bool
    has_ground_truth: bool
    source: Literal["file", "capture"] = Field("file", description="capture: taken by the vehicle's camera "
                                                                   "(POST /scenes/capture); file: uploaded or generated")
    captured_at: float | None = Field(None, description="capture: when it was taken (Unix time, s)")
    depth_scale: float | None = Field(None, description="the depth PNG's value per metre (metres = value / depth_scale)")
    T_world_body: list[list[float]] | None = Field(None, description="capture: the vehicle body's pose at the image's "
                                                                     "time, from its own pose stream (4x4)")
    camera: str | None = Field(None, description="capture: the camera (the vehicle profile's [camera] id; "
                                                 "`recording` for a recording's frame)")
    recording: RecordingRef | None = Field(None, description="capture from a recording: which one and the frame's time")


class SceneDetail(SceneInfo):
    intrinsics: dict[str, float]
    T_world_cam: list[list[float]] = Field(description="the camera's pose in the world (4x4, OpenCV optical); "
                                                       "capture: T_world_body @ the profile's T_body_cam")
    object_intrinsics: dict[str, float] | None = None
    images: dict[str, str] = Field(description="image name -> URL of its PNG")


class SceneList(BaseModel):
    scenes: list[SceneInfo]


class SegmentRequest(StrictModel):
    points: list[tuple[PixelCoord, PixelCoord]] = Field(default_factory=list, max_length=16,
                                                        description="clicks (u, v) on the object image, in pixels")
    box: tuple[PixelCoord, PixelCoord, PixelCoord, PixelCoord] | None = Field(None, description="x0, y0, x1, y1 in pixels")
    text: str | None = Field(None, max_length=200, description="the object's name (backends that understand names)")
    backend: str = Field("tabletop", max_length=40)
    save: bool = Field(True, description="store the mask with the scene (used by its jobs)")


class SegmentResponse(BaseModel):
    scene_id: str
    status: str
    message: str
    backend: str
    score: float | None = None
    saved: bool
    mask_url: str | None = None
    overlay_url: str | None = None
    mask_pixels: int = 0
    timings_ms: dict[str, float] = Field(default_factory=dict)


# ---------------------------------------------------------------------------------------------- jobs
class LocalizerSpec(StrictModel):
    name: str = Field("click", max_length=64, description="a registered localizer: any model backend, `click` or `replay`")
    config: dict[str, Any] = Field(default_factory=dict, description="backend options (never keys: those come from the "
                                                                     "server's environment); for `click`, {pixel: [u, v]} "
                                                                     "to localize at once")


class JobOptions(StrictModel):
    h_offset_m: float | None = Field(None, ge=0.1, le=3.0, allow_inf_nan=False, description="approach height above the release point")
    release_delta_m: float | None = Field(None, ge=0.0, le=0.2, allow_inf_nan=False, description="release this far above contact (δ)")
    clearance_m: float | None = Field(None, ge=0.0, le=1.0, allow_inf_nan=False, description="transit clearance to the scene")
    object_size_m: tuple[Side, Side, Side] | None = Field(None, description="box (x, y, z) in metres, used when the scene has no object view")
    return_to_viewpoint: bool | None = Field(None, description="after the climb, fly the transit back to where the "
                                                               "plan starts (the capture viewpoint), so the camera can "
                                                               "verify the placement; default: on for a scene "
                                                               "captured by the console's camera")


class JobCreate(StrictModel):
    scene_id: str = Field(max_length=80)
    instruction: str | None = Field(None, max_length=500, description="default: the scene's stored instruction")
    localizer: LocalizerSpec = Field(default_factory=LocalizerSpec)
    options: JobOptions = Field(default_factory=JobOptions)


class Override(StrictModel):
    """A new plan revision from the operator or a planner: a point, a yaw, or both."""
    pixel: tuple[PixelCoord, PixelCoord] | None = Field(
        None, description="(u, v) on the scene image, pixels (u right, v down); absent: the current revision's point")
    yaw_deg: float | None = Field(
        None, ge=-360.0, le=360.0, allow_inf_nan=False,
        description="the object's (the gripper's) world yaw at release, degrees ENU about +z (0 = world x, "
                    "counter-clockwise; the held yaw is 90, the vehicle facing north): refinement keeps this yaw - "
                    "at the point when the object fits there, else the nearest free supported spot at it; "
                    "omitted: refinement chooses the yaw")
    via: Literal["page", "api"] = Field("api", description="what made this override, recorded with the revision: the "
                                                           "operator page says `page`; a planner leaves the default "
                                                           "(`3d` is set by the console for clicks in its 3D view)")

    @model_validator(mode="after")
    def _point_or_yaw(self) -> "Override":
        if self.pixel is None and self.yaw_deg is None:
            raise ValueError("give a pixel, a yaw_deg, or both")
        return self


Pixel = Override   # the name before yaw_deg (#23)


class MadeBy(BaseModel):
    via: Literal["localizer", "page", "3d", "api", "replay"] = Field(
        description="what made the revision: the job's localizer, a click on the page's scene image, a click in "
                    "the 3D view, an API call, or a replay")
    session: str | None = Field(None, description="the 3D view session (from its ticket) that clicked")


class Confirm(StrictModel):
    plan_revision: int = Field(ge=0, le=1_000_000, description="the plan revision the operator saw")


class Decline(StrictModel):
    plan_revision: int = Field(ge=0, le=1_000_000, description="the plan revision the operator declines")
    reason: str = Field("declined by the operator", max_length=200)


class ConfirmationRequest(StrictModel):
    plan_revision: int = Field(ge=0, le=1_000_000, description="the plan revision the planner asks the operator to fly")
    by: str = Field("planner", max_length=80, description="who asks (an agent's name), shown to the operator")
    note: str = Field("", max_length=300, description="what the planner wants the operator to know")


class ConfirmationRequestInfo(BaseModel):
    revision: int
    by: str
    note: str = ""
    t: float


class DeclineInfo(BaseModel):
    revision: int = Field(description="the revision the operator declined (a newer one is not declined)")
    reason: str
    t: float


class Abort(StrictModel):
    reason: str = Field("operator abort", max_length=200)


class Transition(BaseModel):
    t: float
    from_state: str | None
    to_state: str
    event: str
    detail: str


class RevisionInfo(BaseModel):
    revision: int
    created_at: float
    source: str
    pixel: list[float] | None = None
    status: str | None = None
    message: str | None = None
    made_by: MadeBy | None = Field(None, description="who/what made this revision (absent on revisions stored "
                                                     "before the console recorded it)")
    yaw_deg: float | None = Field(None, description="the object's yaw at release (world, degrees) in this revision's "
                                                   "plan; absent when the plan carries no yaw")


class Verification(BaseModel):
    """execution.verification: the placement checked by looking (a capture after the flight)."""
    seen: bool = Field(description="the placed object was found near P* as what changed against the capture before")
    p_seen_world: list[float] | None = Field(None, description="where it rests (base point, world m), comparable with P*")
    error_m: float | None = Field(None, description="|p_seen_world - P*|")
    message: str = Field(description="what was seen, e.g. 'placed object seen 0.8 cm from P*', or why not")
    checked: bool = Field(True, description="false when no check could be made (no camera, no capture)")
    before: str | None = Field(None, description="what it was compared with: preflight (a capture before the flight) or scene")
    images: dict[str, str] = Field(default_factory=dict, description="the kept captures: name -> artefact URL")
    ms: float | None = Field(None, description="capture + comparison time")


class Execution(BaseModel):
    """A job's flight: the revision confirmed, the executor's result, the outcome and the check by looking."""
    model_config = ConfigDict(extra="allow")
    id: str
    revision: int
    confirmed_at: float | None = None
    result: dict[str, Any] | None = Field(None, description="the executor's result (status, message, errors, phases)")
    outcome: dict[str, Any] | None = Field(None, description="release error, the simulated rest, the flight's files")
    verification: Verification | None = Field(None, description="the placement checked from a capture after the "
                                                                "flight (absent until it ran; null without a camera)")


class Job(BaseModel):
    model_config = ConfigDict(extra="allow")
    id: str
    url: str
    state: JobState = Field(description="created, localizing, planned, awaiting_confirmation, executing, done, failed, "
                                        "aborted, interrupted (clients should show unknown states as busy)")
    terminal: bool = Field(description="true when nothing more can happen to the job (done, aborted)")
    allowed_actions: list[Literal["override", "confirm", "abort"]]
    revision: int = Field(description="the current plan revision (0 before the first plan); confirm must name it")
    scene_id: str
    instruction: str
    localizer: dict[str, Any]
    options: dict[str, Any]
    status: str | None = Field(None, description="the latest outcome in the shared status vocabulary (ok, no_marker, ...)")
    message: str | None = None
    stage: str | None = Field(None, description="the pipeline stage that failed, when one did")
    stages: dict[str, Any] = Field(default_factory=dict, description="per stage: state and wall time (ms)")
    pixel: list[float] | None = None
    p_init_world: list[float] | None = None
    p_star_world: list[float] | None = None
    localization: dict[str, Any] | None = None
    result: dict[str, Any] | None = Field(None, description="the current revision's full placement result (PLAN.json)")
    execution: Execution | None = None
    replay_of: str | None = None
    confirmation_request: ConfirmationRequestInfo | None = Field(
        None, description="the latest planner request that the operator confirm a revision (POST .../request-confirmation)")
    declined: DeclineInfo | None = Field(None, description="the latest revision the operator declined (POST .../decline)")
    created_at: float
    updated_at: float
    history: list[Transition] | None = None
    revisions: list[RevisionInfo] | None = None


class JobList(BaseModel):
    jobs: list[Job]
    total: int
    limit: int
    offset: int


# ---------------------------------------------------------------------------------------------- multi-step tasks
class TaskStepCreate(StrictModel):
    instruction: str = Field(min_length=1, max_length=500, description="what to place where, e.g. \"place the battery in the red bin\"")
    object: str | None = Field(None, max_length=120, description="the held object's name (recorded with the step)")
    scene_id: str | None = Field(None, max_length=80, description="the scene to place in; none: capture one when the "
                                                                "step starts (needs the camera's capture route)")
    localizer: LocalizerSpec = Field(default_factory=LocalizerSpec)
    options: JobOptions = Field(default_factory=JobOptions)


class TaskCreate(StrictModel):
    name: str | None = Field(None, max_length=120)
    steps: list[TaskStepCreate] = Field(min_length=1, max_length=20, description="placements, run in this order")


class TaskStep(BaseModel):
    index: int
    instruction: str
    object: str | None = None
    scene_id: str | None = None
    localizer: dict[str, Any]
    state: Literal["pending", "running", "done", "failed", "aborted", "interrupted", "skipped"] = Field(
        description="pending, running (its job is localizing, awaiting the operator's confirm or flying), done, failed, "
                    "aborted, interrupted (the console restarted), skipped (an earlier step stopped the task)")
    job_id: str | None = Field(None, description="the step's placement job (GET /api/v1/jobs/{job_id})")
    job_state: str | None = None
    message: str | None = None
    verification: dict[str, Any] | None = Field(None, description="the placement's verification, when the console "
                                                                  "can verify (null: not available here)")
    started_at: float | None = None
    finished_at: float | None = None


class Task(BaseModel):
    id: str
    url: str
    name: str | None = None
    state: Literal["running", "done", "failed", "aborted", "interrupted"]
    current_step: int | None = Field(None, description="the index of the step running now")
    failed_step: int | None = Field(None, description="the index of the step that stopped the task")
    message: str
    steps: list[TaskStep]
    created_at: float
    updated_at: float


class TaskList(BaseModel):
    tasks: list[Task]
    total: int


# ---------------------------------------------------------------------------------------------- vehicle, localizers
class GotoIn(StrictModel):
    position_m: list[float] = Field(min_length=3, max_length=3, description="the vehicle body's target [x, y, z], world m "
                                                                          "(the camera rides on the body)")
    yaw_deg: float | None = Field(None, description="the target heading, world deg from +x towards +y; none: keep it")


class MoveOut(BaseModel):
    id: str
    state: str = Field(description="pending (nothing moves), flying, done, superseded, stale, cancelled, or the "
                                   "flight's ending (aborted, tracking_error, link_lost, ...)")
    position_m: list[float] = Field(description="the body's target, world m")
    yaw_deg: float | None = None
    from_m: list[float] = Field(description="where the body was when the move was planned, world m")
    duration_s: float = Field(description="the path's duration (jerk-limited line plus the hold at the end)")
    distance_m: float
    created_at: float
    confirmed_at: float | None = None
    finished_at: float | None = None
    message: str
    result: dict[str, Any] | None = Field(None, description="the executor's result once it ended")


class VehicleStatusOut(BaseModel):
    model_config = ConfigDict(extra="allow")
    connected: bool
    url: str | None = None
    simulated: bool = False
    link_ok: bool = False
    telemetry_age_s: float | None = None
    armed: bool | None = None
    flight_mode: str | None = None
    landed_state: str | None = None
    p_body_world: list[float] | None = None
    p_gripper_world: list[float] | None = None
    battery: dict[str, float] | None = None
    setpoint: dict[str, float] | None = None
    holder_job_id: str | None = None
    abort_action: str
    last_error: str | None = None
    ready: bool = Field(False, description="connected and brought up (pose source, parameters): a job may fly")
    reconnects: int = 0
    profile: dict[str, Any] | None = Field(None, description="the vehicle profile: name, source, fence, pose source, "
                                                             "placement tolerance (null: none given)")
    position_quality: dict[str, Any] | None = Field(None, description="the estimate (source, covariance) against the "
                                                                      "profile's tolerance; `fix` says what to change")
    reboot_required: list[str] = Field(default_factory=list)
    setup: dict[str, Any] | None = None
    can_fly: bool = True
    fly_refusal: str | None = None
    move: MoveOut | None = Field(None, description="the last move to a viewpoint asked for (POST /vehicle/goto)")


class VehicleSetupOut(BaseModel):
    profile: str
    pose_source: str
    params_set: list[str] = Field(description="the pose source's vehicle parameters set now")
    boot_params: list[str] = Field(description="those of them the autopilot reads at boot only")
    reboot_required: list[str] = Field(description="boot-time parameters changed now: reboot the autopilot")
    message: str


class VehicleConnect(StrictModel):
    url: str = Field(max_length=200, pattern=r"^(udpin|udpout|udp|tcpin|tcpout|tcp|serial)://[^\s]+$",
                     description="MAVLink URL, e.g. udpin://0.0.0.0:14540")
    timeout_s: float = Field(10.0, ge=0.5, le=60.0, allow_inf_nan=False)


class LocalizerInfo(BaseModel):
    name: str
    description: str
    kind: Literal["click", "replay", "editor", "pointer", "consensus"]
    configured: bool = Field(description="usable now (its key is set, or it needs none)")
    key_env: str | None = Field(None, description="the environment variable(s) its key is read from (never the key)")
    model: str | None = None
    needs: str | None = None


class LocalizerList(BaseModel):
    localizers: list[LocalizerInfo]


class PhaseColour(BaseModel):
    name: str = Field(description="a trajectory phase: transit, descent, release, retract")
    colour: str = Field(pattern=r"^#[0-9a-f]{6}$", description="#rrggbb, as the 3D view draws it")


class Info(BaseModel):
    name: str = "AERMANI-PLACE console"
    version: str
    demo: bool
    view3d: bool = Field(False, description="the 3D view runs: open it with POST /api/v1/view3d/ticket")
    view3d_url: str | None = Field(None, description="the 3D view's path on this origin, without a ticket "
                                                     "(the WebSocket needs one)")
    bind: Literal["loopback", "network"] = Field(description="loopback: only this machine can connect; network: "
                                                             "reads need a token too")
    reads_protected: bool = Field(description="GETs, event streams and images need a token (or the session cookie)")
    sqlite_version: str | None = None
    auth: str
    phases: list[PhaseColour] = Field(description="the trajectory's phases in flight order, each with the colour "
                                                  "the 3D view draws it in")
    colours: dict[str, str] = Field(description="the colour (#rrggbb) of every element the 3D view draws: p_init, "
                                                "p_star, each phase, vehicle, gripper, flown, click, frustum")


class SessionInfo(BaseModel):
    role: Literal["operator", "watcher"] = Field(description="operator: the bearer token; watcher: the read-only one")
    reads_protected: bool
    bind: Literal["loopback", "network"]


class ViewTicket(BaseModel):
    path: str = Field(description="load this path (on this origin) in the page's 3D view frame")
    session: str = Field(description="the 3D view session's id: recorded with every revision its clicks make")
    expires_in_s: float = Field(description="the ticket opens connections for this long")
    reconnect_grace_s: float = Field(description="once used, it re-opens a dropped connection for this long")


class ViewShow(StrictModel):
    job_id: str | None = Field(None, max_length=64, description="the job the 3D view should show")
    scene_id: str | None = Field(None, max_length=80, description="or a scene without a plan (the selected scene, "
                                                                  "a capture)")


# ---------------------------------------------------------------------------------------------- camera
class CameraStatus(BaseModel):
    configured: bool = Field(description="the vehicle profile names a camera ([camera] id + T_body_cam)")
    id: str | None = Field(None, description="the camera source (registry kind `camera`), from the profile")
    connected: bool = Field(description="the console holds an open link to the camera now")
    last_error: str | None = None
    frames: int = Field(description="frames read since the console started (previews and captures)")
    T_body_cam: list[list[float]] | None = Field(None, description="the camera's extrinsics from the profile (4x4)")
    pose_samples: int = Field(description="vehicle poses (ODOMETRY) held for placing frames")
    pose_t_s: float | None = Field(None, description="the newest pose's time on the vehicle's clock")
    preview: str | None = Field(None, description="URL of the low-rate JPEG preview")
    source: Literal["live", "recording"] = Field("live", description="recording: `serve --camera-recording`, "
                                                 "scrubbed by time (`at_s` on the preview and the capture)")
    recording: str | None = Field(None, description="recording: its path")
    recording_kind: str | None = Field(None, description="recording: ros1, ros2, mcap or tum")
    duration_s: float | None = Field(None, description="recording: its last colour frame, s after its first")
    at_s: float | None = Field(None, description="recording: the current time (the last previewed or captured), "
                                                 "s after its first colour frame")


class CaptureJob(StrictModel):
    instruction: str | None = Field(None, max_length=500, description="default: the captured scene's instruction")
    localizer: LocalizerSpec = Field(default_factory=LocalizerSpec)
    options: JobOptions = Field(default_factory=JobOptions)


class CaptureRequest(StrictModel):
    name: str | None = Field(None, max_length=120, description="the scene's label (default: 'Capture HH:MM:SS')")
    scene_id: str | None = Field(None, max_length=80, description="default: cap-<UTC time>-<random>")
    instruction: str | None = Field(None, max_length=500, description="default: the held object's scene's instruction")
    object_scene_id: str | None = Field(None, max_length=80, description="the scene whose held-object view the capture "
                                                                         "takes (default: the console's held-object scene; "
                                                                         "the demo: demo-sample)")
    start_job: CaptureJob | None = Field(None, description="also create a job on the capture (as POST /jobs)")
    at_s: float | None = Field(None, description="a recording: the frame's time, s after its first colour frame "
                                                 "(the nearest frame; default the current time); 422 on a live camera")


class CaptureOut(BaseModel):
    scene: SceneDetail
    job: Job | None = Field(None, description="the job started on it, when start_job was given")
    timings_ms: dict[str, float] = Field(description="grab (frame + pose), store (PNG + task written and validated), total")
