"""The vehicle profile: everything a flight depends on that belongs to one vehicle in one place.

One TOML file (shipped ones in vehicle/profiles/) validated by `VehicleProfile`: the connection, PX4's
local frame in the world, the geofence, the speed limits, the placement tolerance and the settle /
release gates, the pose source, the gripper, the abort action, takeoff and landing, the setpoint
stream, and the onboard camera's extrinsics. An unknown field is refused, and every error names its
field (`geofence.floor_m: ...`).

`executor_config(profile, overrides)` is the one place an `ExecutorConfig` is built (tested in
tests/vehicle/test_profile.py): the CLI's flags and the console's options reach the executor only
as overrides of single profile fields, re-validated like the file itself. Without a profile the
built-in one (`default_profile()`) is today's defaults, field for field.
"""
from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any, Literal, Mapping

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, ValidationError, field_validator, model_validator

from pipeline.errors import AermaniError

PROFILES_DIR = Path(__file__).resolve().parent / "profiles"
BUILTIN_NAME = "built-in"
DEFAULT_URL = "udpin://0.0.0.0:14540"
_URL_SCHEMES = ("udpin://", "udpout://", "tcpin://", "tcpout://", "serial://")


class ProfileError(AermaniError):
    """A vehicle profile (or an override of one) that cannot be flown; `problems` are
    (field, message) pairs, the message names every field."""

    def __init__(self, problems: list[tuple[str, str]], source: str | None = None):
        self.problems = problems
        self.source = source
        where = f"vehicle profile {source}: " if source else "vehicle profile: "
        super().__init__(where + "; ".join(f"{f}: {m}" if f else m for f, m in problems))

    @property
    def fields(self) -> list[str]:
        return [f for f, _ in self.problems]


def _at(field: str, message: str) -> ValueError:
    """A model validator's error for one of its fields: the formatter puts `field` into the path."""
    return ValueError(f"@{field}@{message}")


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid")


Vec3 = tuple[float, float, float]


class Connection(_Section):
    url: str = DEFAULT_URL               # MAVSDK connection URL (udpin://0.0.0.0:PORT listens for PX4)
    connect_timeout_s: float = Field(10.0, gt=0)
    health_timeout_s: float = Field(10.0, gt=0)
    command_timeout_s: float = Field(5.0, gt=0)

    @field_validator("url")
    @classmethod
    def _scheme(cls, v: str) -> str:
        if not v.startswith(_URL_SCHEMES):
            raise ValueError(f"{v!r} is not a MAVSDK connection URL (one of {', '.join(_URL_SCHEMES)}...)")
        return v


class Frame(_Section):
    """PX4's local frame (home, where EKF2 puts its origin) in the world: its origin in world metres
    and its yaw - home's x axis (PX4's east) turned by home_yaw_deg from world x about world z.
    PX4 local NED is then north = home y, east = home x, down = -home z (vehicle/frames.py)."""

    home_world_m: Vec3 = (0.0, 0.0, 0.0)
    home_yaw_deg: float = 0.0

    @field_validator("home_world_m", "home_yaw_deg")
    @classmethod
    def _finite(cls, v):
        if not np.all(np.isfinite(np.asarray(v, float))):
            raise ValueError("must be finite")
        return v


class GeofenceSpec(_Section):
    """A box (min_xy_m..max_xy_m) or a simple polygon (polygon_xy_m), world metres, between floor_m and
    ceiling_m (world z). The whole mission - body and gripper - must stay inside."""

    shape: Literal["box", "polygon"] = "box"
    min_xy_m: tuple[float, float] | None = None
    max_xy_m: tuple[float, float] | None = None
    polygon_xy_m: list[tuple[float, float]] | None = None
    floor_m: float = -0.1
    ceiling_m: float = 6.0

    @model_validator(mode="after")
    def _shape(self) -> "GeofenceSpec":
        if self.shape == "box":
            if self.polygon_xy_m is not None:
                raise _at("polygon_xy_m", "only for shape = \"polygon\" (this fence is a box)")
            self.min_xy_m = self.min_xy_m if self.min_xy_m is not None else (-10.0, -10.0)
            self.max_xy_m = self.max_xy_m if self.max_xy_m is not None else (10.0, 10.0)
            lo, hi = np.asarray(self.min_xy_m, float), np.asarray(self.max_xy_m, float)
            if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
                raise _at("min_xy_m", "the box's corners must be finite")
            if np.any(lo >= hi):
                raise _at("max_xy_m", f"{list(self.max_xy_m)} must be above min_xy_m {list(self.min_xy_m)} on x and y")
        else:
            for name in ("min_xy_m", "max_xy_m"):
                if getattr(self, name) is not None:
                    raise _at(name, "only for shape = \"box\" (this fence is a polygon: polygon_xy_m)")
            if self.polygon_xy_m is None:
                raise _at("polygon_xy_m", "a polygon fence needs its outline: [[x, y], ...] in world metres")
            from .fence import polygon_problem
            why = polygon_problem(np.asarray(self.polygon_xy_m, float))
            if why:
                raise _at("polygon_xy_m", why)
        if not (math.isfinite(self.floor_m) and math.isfinite(self.ceiling_m)):
            raise _at("floor_m", "floor and ceiling must be finite")
        if self.ceiling_m <= self.floor_m:
            raise _at("ceiling_m", f"{self.ceiling_m} must be above floor_m {self.floor_m}")
        return self

    def edges_world(self) -> np.ndarray:
        """(N, 2, 3) line segments outlining the fence in the world (for drawing): the outline at the
        floor and at the ceiling, and the corners' verticals."""
        if self.shape == "box":
            (x0, y0), (x1, y1) = self.min_xy_m, self.max_xy_m
            xy = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], float)
        else:
            xy = np.asarray(self.polygon_xy_m, float)
        nxt = np.roll(xy, -1, axis=0)
        z0, z1 = np.full((len(xy), 1), self.floor_m), np.full((len(xy), 1), self.ceiling_m)
        floor = np.stack([np.hstack([xy, z0]), np.hstack([nxt, z0])], axis=1)
        ceiling = np.stack([np.hstack([xy, z1]), np.hstack([nxt, z1])], axis=1)
        verticals = np.stack([np.hstack([xy, z0]), np.hstack([xy, z1])], axis=1)
        return np.concatenate([floor, ceiling, verticals])

    def geofence(self):
        """The executor's fence object."""
        if self.shape == "box":
            from .safety import Geofence
            return Geofence((float(self.min_xy_m[0]), float(self.min_xy_m[1]), float(self.floor_m)),
                            (float(self.max_xy_m[0]), float(self.max_xy_m[1]), float(self.ceiling_m)))
        from .fence import PolygonGeofence
        return PolygonGeofence(tuple((float(x), float(y)) for x, y in self.polygon_xy_m), float(self.floor_m),
                               float(self.ceiling_m))


class Limits(_Section):
    max_speed_m_s: float = Field(2.0, gt=0)          # the whole plan is checked against it before arming
    move_speed_m_s: float = Field(0.5, gt=0)         # takeoff / approach / abort-climb speed
    move_accel_m_s2: float = Field(0.5, gt=0)
    transit_speed_max_m_s: float | None = Field(0.5, gt=0)  # the plan's transit is slowed to this (none: as planned)
    tracking_error_max_m: float = Field(0.15, gt=0)  # in descent and release, else abort + climb
    move_tracking_error_max_m: float = Field(0.5, gt=0)  # in a move to a viewpoint, else stop and hold
    tracking_max_age_s: float = Field(0.25, gt=0)    # checks and gates act only on positions this fresh
    stale_telemetry_s: float = Field(0.8, gt=0)      # no position this long = link lost


class SettleGate(_Section):
    tolerance_m: float = Field(0.05, gt=0)     # at the approach pose before descending (widened to the estimate)
    max_speed_m_s: float = Field(0.1, gt=0)
    wait_s: float = Field(6.0, gt=0)           # else abort + climb


class ReleaseGate(_Section):
    tolerance_m: float = Field(0.01, gt=0)     # gripper point this close to the release point...
    max_speed_m_s: float = Field(0.05, gt=0)   # ...slower than this (mean over speed_window_s)...
    speed_window_s: float = Field(0.25, gt=0)
    dwell_s: float = Field(0.3, ge=0)          # ...both unbroken this long
    wait_s: float = Field(4.0, gt=0)           # else abort + climb
    hold_trim_gain_per_s: float = Field(0.2, ge=0)  # slow integral trim of a steady hold offset (0: off)
    hold_trim_max_m: float = Field(0.05, ge=0)


class Placement(_Section):
    tolerance_m: float = Field(0.03, gt=0)     # how close to the plan the object must be released
    gate_sigma_k: float = Field(2.0, gt=0)     # gates are at least k sigma of the estimate
    require_position_quality: bool = True      # refuse before arming when the estimate cannot support it
    quality_wait_s: float = Field(3.0, gt=0)
    settle: SettleGate = SettleGate()
    release: ReleaseGate = ReleaseGate()


class PoseSourceSpec(_Section):
    """Where the position comes from (vehicle/pose): `vehicle` (the autopilot's own estimate; nothing
    sent), `sitl-truth`, `udp-pose`; `options` are the source's own keyword arguments."""

    name: str = "vehicle"
    set_ekf2_params: bool = True               # the source's EKF2 parameters are set on connect / setup
    options: dict[str, Any] = {}

    @model_validator(mode="after")
    def _known(self) -> "PoseSourceSpec":
        # the project's backend registry holds each source's option model (vehicle/pose/options.py)
        from pipeline import registry
        from pipeline.errors import InputError

        from .pose.registry import KIND, available
        if self.name not in available():
            raise _at("name", f"unknown pose source {self.name!r}; available: {', '.join(available())}")
        try:
            registry.validate_options(KIND, self.name, self.options)
        except InputError as e:
            opt = str(getattr(e, "field", "") or "").split(".")[2:]  # '<kind>.<name>.<option>'
            raise _at(".".join(["options", *opt]) if opt else "options", getattr(e, "problem", None) or str(e)) from None
        return self


class Gripper(_Section):
    p_body_gripper_m: Vec3 = (0.0, 0.0, -0.35)  # the gripper point in the body frame (FLU): 0.35 m below
    instance: int = Field(1, ge=1)               # DO_GRIPPER's gripper instance
    timeout_s: float = Field(5.0, gt=0)          # for the final ack after IN_PROGRESS


class Abort(_Section):
    action: Literal["hold", "climb"] = "hold"    # what abort (Ctrl-C, the console's Abort) does
    safe_z_world_m: float = 2.0                  # gripper altitude an abort climb goes to (never lower than now)


class Takeoff(_Section):
    start_tolerance_m: float = Field(0.3, gt=0)  # farther than this from the plan's start: a straight move first
    liftoff_height_m: float = Field(0.15, gt=0)  # airborne once this far up...
    liftoff_wait_s: float = Field(10.0, gt=0)    # ...within this long (PX4 ramps for MPC_TKO_RAMP_T), else abort
    arm_retry_s: float = Field(5.0, ge=0)        # keep asking while arming / offboard is refused for a moment


class Landing(_Section):
    after_retract: Literal["hold", "land"] = "hold"  # hold: PX4 Hold where the retract ends; land: land there


class Stream(_Section):
    setpoint_rate_hz: float = Field(20.0, gt=2.0, le=100.0)  # PX4 leaves offboard below 2 Hz
    acceleration_feedforward: bool = False
    verify_setpoints: bool = True                # PX4's POSITION_TARGET_LOCAL_NED echo
    stall_detect_s: float = Field(0.5, gt=0)
    echo_rate_hz: float = Field(250.0, gt=0)
    realtime: bool = True                        # ask for SCHED_FIFO for the setpoint thread
    spin_s: float = Field(0.005, ge=0)
    telemetry_event_rate_hz: float = Field(10.0, gt=0)


class Camera(_Section):
    """The onboard camera: which one (`id`, as the capture side names it) and where it sits,
    T_body_cam (4x4, rows; body FLU <- camera optical frame x right, y down, z forward)."""

    id: str = Field(min_length=1)
    description: str = ""
    T_body_cam: list[list[float]]

    @field_validator("T_body_cam")
    @classmethod
    def _se3(cls, v: list[list[float]]) -> list[list[float]]:
        T = np.asarray(v, float)
        if T.shape != (4, 4):
            raise ValueError(f"must be a 4x4 matrix (4 rows of 4), got shape {list(T.shape)}")
        if not np.all(np.isfinite(T)):
            raise ValueError("must be finite")
        if not np.allclose(T[3], [0, 0, 0, 1], atol=1e-9):
            raise ValueError(f"not SE(3): the last row must be [0, 0, 0, 1], got {T[3].tolist()}")
        R = T[:3, :3]
        err = float(np.max(np.abs(R @ R.T - np.eye(3))))
        if err > 1e-6 or np.linalg.det(R) < 0:
            raise ValueError(f"not SE(3): the rotation block is not a proper rotation (|R R^T - I| = {err:.2g}, "
                             f"det {np.linalg.det(R):.3f}); give it orthonormal with det +1")
        return v

    def T(self) -> np.ndarray:
        return np.asarray(self.T_body_cam, float)


class VehicleProfile(_Section):
    name: str = Field(BUILTIN_NAME, min_length=1)
    description: str = ""
    # the project's simulated vehicle (vehicle/sim): the console flies it without a profile file
    simulated: bool = False
    connection: Connection = Connection()
    frame: Frame = Frame()
    geofence: GeofenceSpec = GeofenceSpec()
    limits: Limits = Limits()
    placement: Placement = Placement()
    pose_source: PoseSourceSpec = PoseSourceSpec()
    gripper: Gripper = Gripper()
    abort: Abort = Abort()
    takeoff: Takeoff = Takeoff()
    landing: Landing = Landing()
    stream: Stream = Stream()
    camera: Camera | None = None
    _source: str | None = PrivateAttr(default=None)  # the file it came from (None: built-in)

    @model_validator(mode="after")
    def _home_inside_fence(self) -> "VehicleProfile":
        # the vehicle starts (and an estimate reset puts it) at home: a fence without home cannot be flown
        home = np.asarray(self.frame.home_world_m, float)
        g = self.geofence
        if home[2] < g.floor_m:
            raise _at("geofence.floor_m", f"{g.floor_m} is above home (frame.home_world_m z = {home[2]:g}): "
                                          "the fence excludes home; lower the floor or move home")
        if home[2] > g.ceiling_m:
            raise _at("geofence.ceiling_m", f"{g.ceiling_m} is below home (frame.home_world_m z = {home[2]:g}): "
                                            "the fence excludes home")
        fence = g.geofence()
        if fence.outside(home[None])[0]:
            field = "geofence.polygon_xy_m" if g.shape == "polygon" else "geofence.min_xy_m"
            raise _at(field, f"the fence ({fence.describe()}) excludes home (frame.home_world_m "
                             f"{home.round(3).tolist()}): widen the fence or move home")
        return self

    @property
    def source(self) -> str | None:
        return self._source

    def to_json(self) -> dict[str, Any]:
        """The resolved profile (every default filled in), plus where it came from."""
        return {**self.model_dump(mode="json"), "source": self._source}

    def summary(self) -> dict[str, Any]:
        """What an operator checks before confirming: name, fence, pose source, tolerance."""
        g = self.geofence
        fence = ({"shape": "box", "min_world_m": [*g.min_xy_m, g.floor_m], "max_world_m": [*g.max_xy_m, g.ceiling_m]}
                 if g.shape == "box" else {"shape": "polygon", "polygon_xy_m": [list(p) for p in g.polygon_xy_m],
                                           "floor_m": g.floor_m, "ceiling_m": g.ceiling_m})
        return {"name": self.name, "source": self._source, "simulated": self.simulated, "fence": fence,
                "pose_source": self.pose_source.name, "placement_tolerance_m": self.placement.tolerance_m,
                "connection_url": self.connection.url}


def _problems(e: ValidationError) -> list[tuple[str, str]]:
    out = []
    for err in e.errors(include_url=False):
        loc = [str(x) for x in err["loc"]]
        msg = err["msg"]
        cause = (err.get("ctx") or {}).get("error")
        if cause is not None:
            msg = str(cause)
        if msg.startswith("@"):  # _at(field, message) from a model validator
            sub, msg = msg[1:].split("@", 1)
            loc.append(sub)
        if err["type"] == "extra_forbidden":
            msg = "unknown field (not part of a vehicle profile; check the spelling against vehicle/profiles/sim.toml)"
        elif cause is None and isinstance(err.get("input"), (int, float, str, bool)):
            msg = f"{msg} (got {err['input']!r})"
        out.append((".".join(loc), msg))
    return out


def validate_profile(data: Mapping[str, Any], source: str | None = None) -> VehicleProfile:
    try:
        prof = VehicleProfile.model_validate(dict(data))
    except ValidationError as e:
        raise ProfileError(_problems(e), source) from None
    prof._source = source
    return prof


def resolve_path(name_or_path: str | Path) -> Path:
    """A file path, or the name of a shipped profile (`sim`, `px4-sitl`)."""
    p = Path(name_or_path)
    if not p.exists() and (PROFILES_DIR / f"{name_or_path}.toml").exists():
        return PROFILES_DIR / f"{name_or_path}.toml"
    return p


def load_profile(name_or_path: str | Path) -> VehicleProfile:
    path = resolve_path(name_or_path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise ProfileError([("", f"cannot read it: {e.strerror or e}")], str(path)) from None
    except tomllib.TOMLDecodeError as e:
        raise ProfileError([("", f"not valid TOML: {e}")], str(path)) from None
    return validate_profile(data, str(path))


def shipped_profiles() -> list[Path]:
    return sorted(PROFILES_DIR.glob("*.toml"))


def default_profile() -> VehicleProfile:
    """The built-in profile: today's executor defaults, for a CLI run without --profile."""
    return VehicleProfile()


def apply_overrides(profile: VehicleProfile, overrides: Mapping[str, Any] | None) -> VehicleProfile:
    """The profile with single fields replaced: `{"limits.max_speed_m_s": 1.0, "geofence": {...}}`;
    the result is validated like a file (an override cannot make an unflyable profile)."""
    if not overrides:
        return profile
    data = profile.model_dump()
    for path, value in overrides.items():
        keys = path.split(".")
        node = data
        for k in keys[:-1]:
            if not isinstance(node.get(k), dict):
                if node.get(k) is None and k in node:  # an optional section (camera) being set field by field
                    node[k] = {}
                else:
                    raise ProfileError([(path, "no such profile field to override")], profile.source)
            node = node[k]
        node[keys[-1]] = value
    src = profile.source
    try:
        prof = VehicleProfile.model_validate(data)
    except ValidationError as e:
        raise ProfileError([(f, f"{m} (after the overrides {', '.join(overrides)})" if f.startswith(tuple(overrides)) else m)
                            for f, m in _problems(e)], src) from None
    prof._source = src
    return prof


def config_kwargs(profile: VehicleProfile) -> dict[str, Any]:
    """ExecutorConfig's keyword arguments from a validated profile: every field, named once here."""
    from . import frames
    p = profile
    pl, st, rl = p.placement, p.placement.settle, p.placement.release
    return dict(
        connection_url=p.connection.url, connect_timeout_s=p.connection.connect_timeout_s,
        health_timeout_s=p.connection.health_timeout_s, command_timeout_s=p.connection.command_timeout_s,
        setpoint_rate_hz=p.stream.setpoint_rate_hz,
        T_world_home=frames.home_pose(p.frame.home_world_m, p.frame.home_yaw_deg),
        p_body_gripper=tuple(float(x) for x in p.gripper.p_body_gripper_m),
        geofence=p.geofence.geofence(),
        max_speed_m_s=p.limits.max_speed_m_s, start_tolerance_m=p.takeoff.start_tolerance_m,
        move_speed_m_s=p.limits.move_speed_m_s, move_accel_m_s2=p.limits.move_accel_m_s2,
        transit_speed_max_m_s=p.limits.transit_speed_max_m_s, stale_telemetry_s=p.limits.stale_telemetry_s,
        tracking_error_max_m=p.limits.tracking_error_max_m,
        move_tracking_error_max_m=p.limits.move_tracking_error_max_m,
        approach_tolerance_m=st.tolerance_m, approach_max_speed_m_s=st.max_speed_m_s, settle_wait_s=st.wait_s,
        release_tolerance_m=rl.tolerance_m, release_max_speed_m_s=rl.max_speed_m_s,
        release_speed_window_s=rl.speed_window_s, release_dwell_s=rl.dwell_s, release_wait_s=rl.wait_s,
        acceleration_feedforward=p.stream.acceleration_feedforward,
        hold_trim_gain_per_s=rl.hold_trim_gain_per_s, hold_trim_max_m=rl.hold_trim_max_m,
        gripper_instance=p.gripper.instance, abort_action=p.abort.action, safe_z_world=p.abort.safe_z_world_m,
        end_action=p.landing.after_retract, telemetry_event_rate_hz=p.stream.telemetry_event_rate_hz,
        realtime_stream=p.stream.realtime, stream_spin_s=p.stream.spin_s,
        placement_tolerance_m=pl.tolerance_m, gate_sigma_k=pl.gate_sigma_k,
        require_position_quality=pl.require_position_quality, quality_wait_s=pl.quality_wait_s,
        pose_source=p.pose_source.name, pose_source_options=dict(p.pose_source.options),
        set_ekf2_params=p.pose_source.set_ekf2_params,
        verify_setpoints=p.stream.verify_setpoints, stall_detect_s=p.stream.stall_detect_s,
        echo_rate_hz=p.stream.echo_rate_hz,
        liftoff_height_m=p.takeoff.liftoff_height_m, liftoff_wait_s=p.takeoff.liftoff_wait_s,
        tracking_max_age_s=p.limits.tracking_max_age_s, gripper_timeout_s=p.gripper.timeout_s,
        arm_retry_s=p.takeoff.arm_retry_s,
    )


def executor_config(profile: VehicleProfile | None = None, overrides: Mapping[str, Any] | None = None):
    """THE way to an ExecutorConfig: the profile (built-in when None) with `overrides` (dotted profile
    fields) applied and validated. Raises ProfileError naming the field."""
    from .config import ExecutorConfig
    prof = apply_overrides(profile if profile is not None else default_profile(), overrides)
    try:
        return ExecutorConfig(**config_kwargs(prof))
    except ValueError as e:  # the executor's own checks; the profile's should have caught them first
        raise ProfileError([("", str(e))], prof.source) from None
