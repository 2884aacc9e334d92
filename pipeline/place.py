"""Run the placement stages 2-6 (localize from an edited image or a pixel, ground, object, scene,
refine, plan) and return every intermediate with per-stage wall time and one final status."""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import AermaniError, InputError, Status, StageFailure
from .geometry import RGBDFrame
from .ground import GroundConfig, Grounding, ground_pixel
from .localize.base import LocalizationResult
from .localize.click import validate_pixel
from .localize.marker import MarkerConfig, MarkerDetection, detect_marker
from .objects import ObjectConfig, ObjectGeometry, object_geometry
from .plan import Plan, PlanConfig, plan_top_down
from .refine import Refinement, RefineConfig
from .refine_yaw import refine_with_yaw
from .scene_model import HeightMap, SceneModelConfig, build_scene_model, sensor_model
from .task import ObjectObservation, PlacementTask

STAGES = ("localize", "ground", "object", "scene", "refine", "plan")


@dataclass(frozen=True)
class PlaceConfig:
    marker: MarkerConfig = MarkerConfig()
    ground: GroundConfig = GroundConfig()
    object: ObjectConfig = ObjectConfig()
    scene: SceneModelConfig = SceneModelConfig()
    refine: RefineConfig = RefineConfig()
    plan: PlanConfig = PlanConfig()
    # used when no object observation is given: a box of this size (x, y, z) in metres
    default_object_size_m: tuple[float, float, float] = (0.05, 0.05, 0.05)


@dataclass(eq=False)
class PlacementResult:
    status: Status
    message: str
    stage: str | None = None                 # the stage that failed, None when ok
    pixel: tuple[float, float] | None = None
    p_init_world: np.ndarray | None = None
    p_star_world: np.ndarray | None = None
    timings_ms: dict[str, float] = field(default_factory=dict)
    localization: dict[str, Any] | None = None
    detection: MarkerDetection | None = None
    grounding: Grounding | None = None
    object: ObjectGeometry | None = None
    refinement: Refinement | None = None
    plan: Plan | None = None
    scene_model: HeightMap | None = None

    @property
    def ok(self) -> bool:
        return self.status == Status.OK

    @property
    def trajectory(self):
        return None if self.plan is None else self.plan.trajectory

    def to_json(self) -> dict[str, Any]:
        r = lambda a: None if a is None else [round(float(x), 5) for x in a]  # noqa: E731
        doc: dict[str, Any] = {
            "status": str(self.status), "message": self.message, "stage": self.stage,
            "pixel": None if self.pixel is None else [round(float(self.pixel[0]), 2), round(float(self.pixel[1]), 2)],
            "p_init_world": r(self.p_init_world), "p_star_world": r(self.p_star_world),
            "timings_ms": {k: round(v, 3) for k, v in self.timings_ms.items()},
            "trajectory": [],
        }
        if self.localization is not None:
            doc["localization"] = self.localization
        if self.grounding is not None:
            doc["grounding"] = {"depth_m": round(self.grounding.depth_m, 5), "n_readings": self.grounding.n_readings,
                                "noise_m": round(self.grounding.noise_m, 5),
                                "window_px": self.grounding.window_px}
        if self.object is not None:
            doc["object"] = {"n_points": int(len(self.object.p_world)), "height_m": round(self.object.height_m, 4),
                             "base_point_world": r(self.object.base_point_world),
                             "x_init_m": r(self.object.translation_to(self.p_init_world)) if self.p_init_world is not None else None}
        if self.refinement is not None:
            rf = self.refinement
            doc["refinement"] = {"offset_m": r(rf.offset_m), "searched": rf.searched,
                                 "support_frac": round(rf.support_frac, 3), "message": rf.message}
            if rf.yaw_deg is not None:   # yaw on (RefineConfig.yaw): the object's yaw at release and why
                doc["refinement"].update(yaw_deg=round(rf.yaw_deg, 3), turn_deg=round(rf.turn_deg, 3),
                                         yaw_reason=rf.yaw_reason)
        if self.plan is not None:
            doc.update(self.plan.trajectory.plan_json())
            doc["plan"] = {"planner": self.plan.planner, "approach_p_world": r(self.plan.approach_p_world),
                           "grasp_offset_m": round(self.plan.grasp_offset_m, 4),
                           "duration_s": round(self.plan.trajectory.duration_s, 3),
                           "unseen_transit_m": round(self.plan.unseen_transit_m, 3),
                           "unseen_spans_world": [[r(a), r(b)] for a, b in self.plan.unseen_spans_world],
                           "returns_to_start": self.plan.returns_to_start,
                           "waypoints_world": [r(p) for p in self.plan.waypoints_world]}
        return doc


def _default_object(size_m) -> ObjectGeometry:
    sx, sy, sz = size_m
    g = np.stack(np.meshgrid(np.linspace(-sx / 2, sx / 2, 6), np.linspace(-sy / 2, sy / 2, 6),
                             np.linspace(0, sz, 4), indexing="ij"), -1).reshape(-1, 3)
    base = np.nonzero(g[:, 2] == 0)[0]
    return ObjectGeometry(p_world=g, base_idx=base, base_point_world=np.zeros(3), height_m=float(sz))


class _Clock:
    def __init__(self, timings: dict[str, float], on_stage=None):
        self.t = time.perf_counter()
        self.timings = timings
        self.on_stage = on_stage

    def lap(self, stage: str) -> None:
        now = time.perf_counter()
        self.timings[stage] = self.timings.get(stage, 0.0) + (now - self.t) * 1e3
        self.t = now
        if self.on_stage is not None:
            self.on_stage(stage, self.timings[stage])


def place(scene: RGBDFrame, obj: ObjectObservation | None, pixel=None, edited: np.ndarray | None = None,
          config: PlaceConfig = PlaceConfig(), scene_model: HeightMap | None = None,
          start_p_world=None, localization: LocalizationResult | None = None,
          on_stage=None, object_geom: ObjectGeometry | None = None, instruction: str | None = None,
          yaw_deg: float | None = None) -> PlacementResult:
    """Stages 2-6. Give exactly one of `pixel` (User-Click path), `edited` (marker path) or
    `localization` (a backend's result). Never raises for a stage failure: the result's status and
    message say what happened; bad input raises InputError. `on_stage(stage, ms)` is called as
    each stage ends (the console's progress), on the calling thread. `object_geom` is `obj`'s
    geometry when the caller keeps it (the console: once per scene), else it is computed here.
    `instruction` can say how to turn the object (refine_yaw.yaw_preference); `yaw_deg` is an
    operator's world yaw for it (refinement keeps it)."""
    given = sum(x is not None for x in (pixel, edited, localization))
    if given != 1:
        raise InputError("pixel/edited", "give exactly one of a pixel, an edited image or a localization result")
    t_start = time.perf_counter()
    timings: dict[str, float] = {}
    clock = _Clock(timings, on_stage)
    res = PlacementResult(status=Status.OK, message="", timings_ms=timings)
    try:
        # 2. localize
        if edited is not None:
            det = detect_marker(scene.color, edited, config.marker)
            res.detection = det
            res.localization = {"backend": "marker", **det.summary()}
            if det.status != Status.OK:
                res.pixel = det.pixel
                raise StageFailure(det.status, det.message)
            pixel = det.pixel
        elif localization is not None:
            res.localization = localization.to_json()
            if not localization.ok:
                res.pixel = localization.pixel
                raise StageFailure(localization.status, localization.message or f"localization failed: {localization.status}")
            pixel = localization.pixel
        res.pixel = validate_pixel(pixel, scene.width, scene.height)
        clock.lap("localize")
        # 3. ground
        g = ground_pixel(scene, res.pixel, config.ground, sensor_model(config.scene.sensor))
        res.grounding, res.p_init_world = g, g.p_init_world
        clock.lap("ground")
        # 4. object
        if object_geom is not None:
            og = object_geom
        else:
            og = object_geometry(obj, config.object) if obj is not None else _default_object(config.default_object_size_m)
        res.object = og
        clock.lap("object")
        # 5. scene geometry + refinement
        hm = scene_model if scene_model is not None else build_scene_model(scene, config.scene)
        res.scene_model = hm
        clock.lap("scene")
        rf = refine_with_yaw(og, g.p_init_world, hm, config.refine, noise_m=g.noise_m, instruction=instruction,
                             yaw_deg=yaw_deg)
        res.refinement, res.p_star_world = rf, rf.p_star_world
        clock.lap("refine")
        # 6. plan
        res.plan = plan_top_down(rf.p_star_world, og.height_m, hm, config.plan, start_p_world, yaw_deg=rf.yaw_deg,
                                 start_yaw_deg=None if rf.yaw_deg is None else config.refine.held_yaw_deg)
        clock.lap("plan")
        res.message = rf.message + f"; {res.plan.planner} path, {res.plan.trajectory.duration_s:.1f} s"
        if res.plan.unseen_transit_m > 0:
            res.message += (f"; {res.plan.unseen_transit_m:.2f} m of the transit crosses space the scene camera did not "
                            "see (no path through seen-free space was found): fly it slowly or look first")
    except StageFailure as e:
        stage = next((s for s in STAGES if s not in timings), "plan")
        clock.lap(stage)
        res.status, res.message, res.stage = e.status, e.message, stage
    except InputError as e:
        stage = next((s for s in STAGES if s not in timings), None)
        if stage in (None, "localize") and res.pixel is None:
            raise  # the caller's input is wrong: let them see which field
        res.status, res.message, res.stage = Status.INVALID_INPUT, str(e), stage
    timings["total"] = (time.perf_counter() - t_start) * 1e3
    return res


def place_with_localization(scene: RGBDFrame, obj: ObjectObservation | None, loc: LocalizationResult,
                            config: PlaceConfig = PlaceConfig(), scene_model: HeightMap | None = None,
                            start_p_world=None, instruction: str | None = None) -> PlacementResult:
    return place(scene, obj, localization=loc, config=config, scene_model=scene_model, start_p_world=start_p_world,
                 instruction=instruction)


def config_for_task(task: PlacementTask, config: PlaceConfig = PlaceConfig()) -> PlaceConfig:
    """config with the scene model of the task's sensor (task.json scene.sensor), when it names one."""
    if task.sensor is None or task.sensor == config.scene.sensor:
        return config
    from dataclasses import replace
    return replace(config, scene=replace(config.scene, sensor=task.sensor))


def place_task(task: PlacementTask, pixel=None, edited=None, config: PlaceConfig = PlaceConfig(),
               start_p_world=None) -> PlacementResult:
    return place(task.scene, task.object, pixel=pixel, edited=edited, config=config_for_task(task, config),
                 start_p_world=start_p_world, instruction=task.instruction)
