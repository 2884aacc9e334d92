"""The plan layer (/plan/...): P_init and P* with labels, the object cloud at each, the refinement
offset, the trajectory by phase, its start and the release point, and a failed plan's status.

Its nodes are made once and then updated in place (points, positions, texts, visibility): a new
node costs the browser a shader/geometry set-up (hundreds of ms under software WebGL) where an
update costs a buffer upload. Nodes a plan does not use are hidden, not removed."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from ..phases import COLOURS, WIDTH_PX
from .plan_view import PlanView, phase_segments

if TYPE_CHECKING:
    import viser

# The retract climbs the descent's own vertical line, where it would be hidden: it is drawn this far
# beside it (the legend says so; the stored trajectory is unchanged).
RETRACT_BESIDE_M = 0.02
SAME_POINT_M = 0.01        # P_init and P* closer than this: one label says "P* = P_init"
OFFSET_LINE_MIN_M = 0.005  # refinement moved the point at least this far: a line shows it


def _upsert(h, make: Callable[[], Any], **props):
    """`h` updated with `props` and shown, or made by `make()` when there is none yet."""
    if h is None:
        return make()
    for k, v in props.items():
        setattr(h, k, v)
    if not h.visible:
        h.visible = True
    return h


@dataclass
class Marker:
    """A point as a small sphere, with a label above it when it has one."""
    sphere: "viser.IcosphereHandle"
    label: "viser.LabelHandle | None" = None


@dataclass
class PlanLayer:
    root: "viser.FrameHandle"
    p_init: Marker | None = None
    p_star: Marker | None = None
    release: Marker | None = None
    object_at_init: "viser.PointCloudHandle | None" = None
    object_at_star: "viser.PointCloudHandle | None" = None
    refine_offset: "viser.LineSegmentsHandle | None" = None
    trajectory: dict[str, "viser.LineSegmentsHandle"] = field(default_factory=dict)
    start: "viser.IcosphereHandle | None" = None
    footprint: "viser.LineSegmentsHandle | None" = None
    unseen: "viser.LineSegmentsHandle | None" = None
    unseen_label: "viser.LabelHandle | None" = None
    status: "viser.LabelHandle | None" = None

    def nodes(self) -> dict[str, Any]:
        out: dict[str, Any] = {"/plan": self.root}
        for name in ("p_init", "p_star", "release"):
            m: Marker | None = getattr(self, name)
            if m is not None:
                out[f"/plan/{name}"] = m.sphere
                if m.label is not None:
                    out[f"/plan/{name}/label"] = m.label
        for name in ("object_at_init", "object_at_star", "refine_offset", "start", "footprint", "unseen", "unseen_label", "status"):
            if getattr(self, name) is not None:
                out[f"/plan/{name}"] = getattr(self, name)
        out.update({f"/plan/trajectory/{ph}": h for ph, h in self.trajectory.items()})
        return out


class PlanPainter:
    """Draws a PlanView into a PlanLayer (inside the caller's lock and atomic block)."""

    def __init__(self, scene: "viser.SceneApi", layer: PlanLayer):
        self.s, self.layer = scene, layer
        self.used: set[str] = {"/plan"}

    def draw(self, view: PlanView, beside_m: np.ndarray) -> None:
        rev = f" (rev {view.revision})"
        self._objects(view)
        same = (view.p_init_world is not None and view.p_star_world is not None
                and np.linalg.norm(view.p_star_world - view.p_init_world) < SAME_POINT_M)
        L = self.layer
        if view.p_init_world is not None:  # drawn under P* when they coincide: one label says so
            L.p_init = self._marker("p_init", L.p_init, view.p_init_world, COLOURS["p_init"], 0.016,
                                    None if same else "P_init" + rev, "bottom-right")
        if view.p_star_world is not None:
            turn = f" · turn {view.turn_deg:+.0f}°" if abs(view.turn_deg) >= 0.5 else ""
            L.p_star = self._marker("p_star", L.p_star, view.p_star_world, COLOURS["p_star"], 0.018,
                                    ("P* = P_init" if same else "P*") + rev + turn, "top-left")
        self._refine_offset(view)
        self._trajectory(view, beside_m)
        self._unseen(view)
        self._footprint(view)
        if view.release_p_world is not None:
            L.release = self._marker("release", L.release, view.release_p_world, COLOURS["release"], 0.014, "release",
                                     "bottom-left", label_dz=0.05)
        self._status(view)
        for name, h in L.nodes().items():
            if name not in self.used and h.visible:
                h.visible = False
        if not L.root.visible:
            L.root.visible = True

    def _objects(self, view: PlanView) -> None:
        for attr, key, pts in (("object_at_init", "p_init", view.object_at_init_world),
                               ("object_at_star", "p_star", view.object_at_star_world)):
            if pts is None:
                continue
            name = f"/plan/{attr}"
            self.used.add(name)
            def make(n=name, p=pts, c=COLOURS[key]):
                return self.s.add_point_cloud(n, p.astype(np.float32), c, point_size=0.006, precision="float32",
                                              point_shape="circle", point_shading="flat")
            setattr(self.layer, attr, _upsert(getattr(self.layer, attr), make, points=pts.astype(np.float32)))

    def _refine_offset(self, view: PlanView) -> None:
        if view.p_init_world is None or view.p_star_world is None or \
                np.linalg.norm(view.p_star_world - view.p_init_world) <= OFFSET_LINE_MIN_M:
            return
        # how far refinement moved the point: a thin line P_init -> P*
        seg = np.stack([view.p_init_world, view.p_star_world])[None].astype(np.float32)
        self.used.add("/plan/refine_offset")
        self.layer.refine_offset = _upsert(self.layer.refine_offset, lambda: self.s.add_line_segments(
            "/plan/refine_offset", seg, (255, 255, 255), thickness=2.0, thickness_units="screen"), points=seg)

    def _trajectory(self, view: PlanView, beside_m: np.ndarray) -> None:
        if view.trajectory_p_world is None or len(view.trajectory_p_world) < 2:
            return
        segs = phase_segments(view.trajectory_p_world, view.trajectory_phase)
        if "retract" in segs:  # it climbs the descent's own line: drawn beside it, or it hides
            segs["retract"] = segs["retract"] + beside_m
        for ph, seg in segs.items():
            name = f"/plan/trajectory/{ph}"
            self.used.add(name)
            def make(n=name, g=seg, c=COLOURS[ph], w=WIDTH_PX[ph]):
                return self.s.add_line_segments(n, g, c, thickness=w, thickness_units="screen")
            self.layer.trajectory[ph] = _upsert(self.layer.trajectory.get(ph), make, points=seg)
        start = view.trajectory_p_world[0]
        self.used.add("/plan/start")
        self.layer.start = _upsert(self.layer.start, lambda: self.s.add_icosphere(
            "/plan/start", radius=0.012, color=COLOURS["transit"], position=start, subdivisions=2, material="toon3"),
            position=start)

    def _footprint(self, view: PlanView) -> None:
        """The object's outline where it will rest, at its yaw: a closed loop just above the surface."""
        fp = view.footprint_world
        if fp is None or len(fp) < 3:
            return
        loop = (fp + [0.0, 0.0, 0.003]).astype(np.float32)
        seg = np.stack([loop, np.roll(loop, -1, axis=0)], axis=1)
        self.used.add("/plan/footprint")
        self.layer.footprint = _upsert(self.layer.footprint, lambda: self.s.add_line_segments(
            "/plan/footprint", seg, COLOURS["p_star"], thickness=3.0, thickness_units="screen"), points=seg)

    def _unseen(self, view: PlanView) -> None:
        """The transit's stretches through space the camera did not see free: a wide red band under
        the transit line, labelled with their length (Confirm names it too)."""
        sp = view.unseen_spans_world
        if sp is None:
            return
        seg = sp.astype(np.float32)
        self.used.update({"/plan/unseen", "/plan/unseen_label"})
        self.layer.unseen = _upsert(self.layer.unseen, lambda: self.s.add_line_segments(
            "/plan/unseen", seg, COLOURS["unseen"], thickness=WIDTH_PX["unseen"], thickness_units="screen"), points=seg)
        length_m = float(np.linalg.norm(sp[:, 1] - sp[:, 0], axis=1).sum())
        text, pos = f"unseen {length_m:.2f} m", sp[0].mean(axis=0) + [0.0, 0.0, 0.06]
        self.layer.unseen_label = _upsert(self.layer.unseen_label, lambda: self.s.add_label(
            "/plan/unseen_label", text, position=pos, anchor="bottom-center"), text=text, position=pos)

    def _status(self, view: PlanView) -> None:
        if view.status == "ok":
            return
        at = view.p_star_world if view.p_star_world is not None else view.p_init_world
        if at is None:
            return
        text, pos = f"{view.status}: {view.message}"[:160], at + [0, 0, 0.08]
        self.used.add("/plan/status")
        self.layer.status = _upsert(self.layer.status, lambda: self.s.add_label(
            "/plan/status", text, position=pos, anchor="bottom-center"), text=text, position=pos)

    def _marker(self, key: str, m: Marker | None, p, colour, radius: float, text: str | None, anchor: str,
                label_dz: float = 0.0) -> Marker:
        name = f"/plan/{key}"
        p = np.asarray(p, float)
        sphere = _upsert(None if m is None else m.sphere, lambda: self.s.add_icosphere(
            name, radius=radius, color=colour, position=p, subdivisions=2, material="toon3"), position=p)
        self.used.add(name)
        label = None if m is None else m.label
        if text is not None:
            lp = (0.0, 0.0, radius * 1.5 + label_dz)
            label = _upsert(label, lambda: self.s.add_label(name + "/label", text, position=lp, anchor=anchor,
                                                            font_screen_scale=0.9), text=text)
            self.used.add(name + "/label")
        return Marker(sphere, label)


def beside_offset(camera: tuple[np.ndarray, np.ndarray] | None) -> np.ndarray:
    """RETRACT_BESIDE_M sideways as seen from the default view (so descent and retract read as two
    parallel lines, down and up)."""
    if camera is None:
        return np.array([RETRACT_BESIDE_M, 0.0, 0.0], np.float32)
    d = camera[1] - camera[0]
    side = np.array([-d[1], d[0], 0.0])
    n = np.linalg.norm(side)
    side = side / n if n > 1e-9 else np.array([1.0, 0.0, 0.0])
    return (side * RETRACT_BESIDE_M).astype(np.float32)
