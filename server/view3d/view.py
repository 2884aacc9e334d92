"""View3D: one viser server showing one scene, one plan and the live vehicle to every connected tab
(the layers: scene_layer.py, plan_layer.py, vehicle_layer.py)."""
from __future__ import annotations

import logging
import threading
import time
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from ..phases import COLOURS, PHASES
from .camera import frame_camera, set_camera
from .guard import only_with_secret
from .plan_layer import PlanLayer, PlanPainter, beside_offset
from .plan_view import PlanView, plan_focus_points
from .scene_layer import PreparedScene, SceneLayer, draw_scene, prepare_scene
from .vehicle_layer import ClickMarker, VehicleLayer, remove_nodes

if TYPE_CHECKING:
    from pipeline.geometry import RGBDFrame
    from pipeline.scene_model import HeightMap

log = logging.getLogger("server.view3d")
SCENE_CACHE = 4   # prepared scenes kept: each holds ~2-4 MB of arrays


class View3D:
    """One viser server showing one scene, one plan and the live vehicle to every connected tab."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0, *, max_scene_points: int = 150_000,
                 click_modifier: str | None = None, label: str | None = "AERMANI-PLACE 3D view",
                 upstream_secret: str | None = None):
        """`upstream_secret`: viser then answers only WebSocket upgrades that carry it (the console's
        relay, server/view3d_door.py) and serves no page of its own; without it (tests, scripts)
        viser is open on its port as viser always is."""
        import viser  # lazy: ~0.5 s import

        self._host = host
        if upstream_secret is None:
            self._server = viser.ViserServer(host=host, port=port, label=label, verbose=False)
        else:
            with only_with_secret(upstream_secret):
                self._server = viser.ViserServer(host=host, port=port, label=label, verbose=False)
        self.guarded = upstream_secret is not None
        self._server.scene.set_up_direction("+z")
        # No HDR environment map: its PMREM pass is the slowest step of a tab's first picture (tens
        # of seconds under software WebGL, canvas faded meanwhile); the default lights suffice for
        # the few meshes here. No shadows either: a placement view needs none, they cost frames.
        self._server.scene.configure_environment_map(None)
        self._server.scene.configure_default_lights(enabled=True, cast_shadow=False)
        self._max_points = int(max_scene_points)
        self._click_modifier = click_modifier
        self._lock = threading.RLock()
        # what is drawn now, one layer each (None: nothing of it drawn yet)
        self._scene: PreparedScene | None = None
        self._scene_layer: SceneLayer | None = None
        self._plan_layer: PlanLayer | None = None
        self._vehicle: VehicleLayer | None = None
        self._fence = None        # the vehicle profile's geofence outline (/fence)
        self._seen: list[Any] = []  # the verification's seen object (/verify): sphere + label
        self._click = ClickMarker()
        self._scene_cache: dict[str, PreparedScene] = {}  # scene_id -> prepared arrays (not re-sent while shown)
        self._plan: PlanView | None = None
        self._plan_shown_at: float | None = None
        self._camera: tuple[np.ndarray, np.ndarray] | None = None
        self._framed_job: str | None = None
        self._callbacks: list[Callable[[np.ndarray], None]] = []
        self._click_registered = False
        self._stopped = False
        self._scene_sends = 0
        gui = self._server.gui
        gui.configure_theme(control_width="small", show_logo=False, show_share_button=False)
        self._legend = gui.add_html(legend_html(), order=0)
        self._collision_box = gui.add_checkbox("Collision geometry", False, hint=(
            "Show the scene as the planner sees it: the highest observed surface per cell (height map)"), order=1)
        self._collision_box.on_update(lambda _e: self._apply_collision_visibility())

    # ---------------------------------------------------------------- server
    @property
    def port(self) -> int:
        """The port viser really bound (it moves to the next one when the asked one is taken)."""
        return int(self._server.get_port())

    @property
    def server(self):
        """The underlying viser.ViserServer (for extra drawings; keep names out of /scene, /plan, /vehicle)."""
        return self._server

    def url(self, camera_from=None, look_at=None, *, host: str | None = None, hide_logo: bool = True,
            dark: bool = False) -> str:
        """The page to embed. Without camera_from/look_at the server's initial camera applies (set
        from the shown scene, and moved in open tabs when the scene changes); giving them pins the
        camera for this URL (URL parameters win over the server's)."""
        h = host or ("127.0.0.1" if self._host in ("0.0.0.0", "", "::") else self._host)
        params: dict[str, str] = {}
        if camera_from is not None:
            params["initialCameraPosition"] = ",".join(f"{float(x):.4f}" for x in camera_from)
        if look_at is not None:
            params["initialCameraLookAt"] = ",".join(f"{float(x):.4f}" for x in look_at)
        if camera_from is not None or look_at is not None:
            params["initialCameraUp"] = "0,0,1"
        if hide_logo:
            params["hideViserLogo"] = ""
        if dark:
            params["darkMode"] = ""
        q = "&".join(k if v == "" else f"{k}={v}" for k, v in params.items())
        return f"http://{h}:{self.port}/" + (f"?{q}" if q else "")

    def n_clients(self) -> int:
        return len(self._server.get_clients())

    def stop(self) -> None:
        with self._lock:
            if self._stopped:
                return
            self._stopped = True
        self._server.stop()

    # ---------------------------------------------------------------- scene
    def show_scene(self, scene_id: str, frame: "RGBDFrame", scene_model: "HeightMap | None" = None) -> None:
        """Draw the scene (cloud, camera frustum with its image, hidden collision geometry) and point
        the open tabs' cameras at it. Re-showing the shown scene_id sends nothing."""
        with self._lock:
            if self._scene is not None and self._scene.scene_id == scene_id:
                return
            sc = self._scene_cache.pop(scene_id, None) or prepare_scene(scene_id, frame, self._max_points)
            self._scene_cache[scene_id] = sc
            while len(self._scene_cache) > SCENE_CACHE:
                self._scene_cache.pop(next(iter(self._scene_cache)))
            if scene_model is None:
                from pipeline.scene_model import build_scene_model
                scene_model = build_scene_model(frame)
            with self._server.atomic():
                if self._scene_layer is not None:
                    remove_nodes(self._scene_layer.nodes())
                self._click.remove()
                self._scene_layer = draw_scene(self._server.scene, sc, scene_model)
                self._scene = sc
                self._scene_sends += 1
                self._camera = set_camera(self._server, sc.camera_from, sc.look_at)
                self._framed_job = None   # the next plan on this scene is framed again
            self._apply_collision_visibility()

    def _apply_collision_visibility(self) -> None:
        with self._lock:
            if self._scene_layer is not None:
                self._scene_layer.show_collision(bool(self._collision_box.value))

    def set_collision_visible(self, visible: bool) -> None:
        """Same as ticking the "Collision geometry" checkbox (it follows)."""
        self._collision_box.value = bool(visible)
        self._apply_collision_visibility()

    # ---------------------------------------------------------------- plan
    def show_plan(self, view: PlanView | None) -> None:
        """Replace the drawn plan with `view` (None clears it). All of it reaches a tab at once."""
        s = self._server.scene
        with self._lock, self._server.atomic():
            # the camera frames a job's plan once: not again for its revisions, nor after a clear
            new_job = view is not None and view.job_id != self._framed_job
            self._plan = view
            self._plan_shown_at = time.time()
            if self._plan_layer is None:
                self._plan_layer = PlanLayer(root=s.add_frame("/plan", show_axes=False, visible=view is not None))
            if view is None:
                if self._plan_layer.root.visible:
                    self._plan_layer.root.visible = False
                return
            if new_job and self._scene is not None:  # a new job: frame its plan; revisions keep the operator's view
                self._framed_job = view.job_id
                self._camera = set_camera(self._server, *frame_camera(
                    self._scene.frame.T_world_cam, plan_focus_points(view), radius_m=0.35, focus_world=view.p_star_world))
            PlanPainter(s, self._plan_layer).draw(view, beside_offset(self._camera))

    # ---------------------------------------------------------------- vehicle
    def update_vehicle(self, p_body_world, p_gripper_world) -> None:
        """Move the live vehicle and extend its flown (gripper) path. Cheap: handle updates only,
        and only the last <= 64-segment chunk of the path is re-sent. Safe from any thread."""
        pb = np.asarray(p_body_world, float).reshape(3)
        pg = np.asarray(p_gripper_world, float).reshape(3)
        if not (np.all(np.isfinite(pb)) and np.all(np.isfinite(pg))):
            return
        s = self._server.scene
        with self._lock, self._server.atomic():
            if self._vehicle is None:
                self._vehicle = VehicleLayer.draw(s, pb, pg)
            else:
                self._vehicle.move_to(pb, pg)
            self._vehicle.record(s, pb, pg)

    def clear_flight(self) -> None:
        with self._lock, self._server.atomic():
            if self._vehicle is not None:
                self._vehicle.remove()
            self._vehicle = None

    # ---------------------------------------------------------------- verification
    def show_verification(self, p_seen_world, text: str | None) -> None:
        """Where the check after the flight saw the placed object (None clears it)."""
        s = self._server.scene
        with self._lock, self._server.atomic():
            for h in self._seen:
                h.remove()
            self._seen = []
            if p_seen_world is None:
                return
            p = np.asarray(p_seen_world, float)
            self._seen = [s.add_icosphere("/verify/seen", radius=0.014, color=COLOURS["seen"], position=p,
                                          subdivisions=2, material="toon3"),
                          s.add_label("/verify/seen/label", text or "seen", position=(0.0, 0.0, 0.05),
                                      anchor="bottom-center", font_screen_scale=0.9)]

    # ---------------------------------------------------------------- fence
    def show_fence(self, segments_world) -> None:
        """Outline the vehicle profile's geofence ((N, 2, 3) segments, world metres; None removes it).
        Drawn once per profile: it does not follow the scene or the plan."""
        from ..phases import COLOURS
        with self._lock, self._server.atomic():
            if self._fence is not None:
                self._fence.remove()
                self._fence = None
            if segments_world is not None and len(segments_world):
                self._fence = self._server.scene.add_line_segments(
                    "/fence", np.asarray(segments_world, np.float32), COLOURS["fence"], thickness=2.0,
                    thickness_units="screen")

    # ---------------------------------------------------------------- clicks
    def on_scene_click(self, callback: Callable[[np.ndarray], None]) -> None:
        """Call `callback(p_world)` (shape (3,), float64) when a click in the 3D view hits the scene.

        The callback runs on a viser worker thread, not on any asyncio loop: from an async app, hand
        the point over with `loop.call_soon_threadsafe(...)`. Clicks that hit nothing are ignored."""
        with self._lock:
            self._callbacks.append(callback)
            self._register_click()

    def enable_clicks(self) -> None:
        """Make viser's client send scene clicks without acting on any that reach viser itself: the
        console's door takes clicks out of the relayed stream and calls handle_click_ray with the
        session that clicked, so a click that arrives here came around the door and changes nothing."""
        with self._lock:
            self._register_click()

    def _register_click(self) -> None:
        if not self._click_registered:
            self._click_registered = True
            self._server.scene.on_click(modifier=self._click_modifier)(self._on_viser_click)

    def _on_viser_click(self, event) -> None:
        if self.guarded:
            log.warning("a 3D click reached viser directly (not through the console's door): ignored")
            return
        self.handle_click_ray(event.ray_origin, event.ray_direction)

    def handle_click_ray(self, ray_origin_world, ray_direction_world) -> np.ndarray | None:
        """What a click does: cast, mark the hit, call the callbacks (on the calling thread)."""
        hit = self.raycast(ray_origin_world, ray_direction_world)
        if hit is None:
            return None
        with self._lock:
            self._click.mark(self._server.scene, hit)
            callbacks = list(self._callbacks)
        for cb in callbacks:
            try:
                cb(hit.copy())
            except Exception:  # one failing listener must not silence the others or viser's thread
                log.exception("3D view click callback failed")
        return hit

    def raycast(self, ray_origin_world, ray_direction_world) -> np.ndarray | None:
        """First hit of the ray on the shown scene's surface (triangulated depth), in world; None on a
        miss or when no scene is shown."""
        with self._lock:
            sc = self._scene
        if sc is None:
            return None
        o = np.asarray(ray_origin_world, float).reshape(3)
        d = np.asarray(ray_direction_world, float).reshape(3)
        n = np.linalg.norm(d)
        if not (np.all(np.isfinite(o)) and np.isfinite(n)) or n < 1e-12:
            return None
        return sc.cast(o, d / n)

    def scene_pixel_of(self, p_world) -> tuple[float, float] | None:
        """The scene-image pixel (u, v) that sees `p_world` (for the override API), None when it
        falls outside the image or behind the camera."""
        with self._lock:
            sc = self._scene
        if sc is None:
            return None
        from pipeline.geometry import project_world

        f = sc.frame
        uv, z = project_world(np.asarray(p_world, float).reshape(1, 3), f.intrinsics, f.T_world_cam)
        u, v = float(uv[0, 0]), float(uv[0, 1])
        if not (z[0] > 0 and 0 <= u <= f.width - 1 and 0 <= v <= f.height - 1):
            return None
        return u, v

    # ---------------------------------------------------------------- state
    def _nodes(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for layer in (self._scene_layer, self._plan_layer, self._vehicle, self._click):
            if layer is not None:
                out.update(layer.nodes())
        if self._fence is not None:
            out["/fence"] = self._fence
        return out

    def state(self) -> dict[str, Any]:
        """What is drawn now (for tests and the page's fallback when WebGL is missing)."""
        with self._lock:
            sc, pv, veh = self._scene, self._plan, self._vehicle
            drawn = self._nodes()

            def shown(name: str) -> bool:   # a node shows when it and every parent is visible
                parts = name.strip("/").split("/")
                return all(h is None or h.visible
                           for h in (drawn.get("/" + "/".join(parts[:i])) for i in range(1, len(parts) + 1)))

            nodes = {n: {"visible": bool(h.visible), "shown": shown(n)} for n, h in sorted(drawn.items())}
            path = np.asarray(veh.path_points) if veh is not None and veh.path_points else np.zeros((0, 3))
            return {
                "port": self.port,
                "clients": self.n_clients(),
                "scene_id": None if sc is None else sc.scene_id,
                "n_scene_points": 0 if sc is None else int(len(sc.p_world)),
                "scene_sends": self._scene_sends,
                "n_collision_cells": 0 if sc is None else sc.n_collision_cells,
                "collision_visible": bool(self._collision_box.value),
                "camera": None if self._camera is None else {"position": [round(float(x), 4) for x in self._camera[0]],
                                                             "look_at": [round(float(x), 4) for x in self._camera[1]]},
                "job_id": None if pv is None else pv.job_id,
                "revision": None if pv is None else pv.revision,
                "plan_status": None if pv is None else pv.status,
                "plan_phases": [] if pv is None or pv.trajectory_phase is None else
                [p for p in PHASES if p in set(pv.trajectory_phase)],
                "nodes": nodes,
                "vehicle": None if veh is None else {"p_body_world": veh.p_body_world.round(4).tolist(),
                                                     "p_gripper_world": veh.p_gripper_world.round(4).tolist()},
                "flown_path_points": int(len(path)),
                "flown_path_length_m": float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum()) if len(path) > 1 else 0.0,
                "last_click_world": None if self._click.last_world is None else self._click.last_world.round(4).tolist(),
                "n_clicks": self._click.n_clicks,
            }


def legend_html() -> str:
    def sw(key, text):
        r, g, b = COLOURS[key]
        return (f'<span style="display:inline-block;width:12px;height:12px;background:rgb({r},{g},{b});'
                f'border:1px solid #555;margin-right:4px;vertical-align:middle"></span>{text}')
    rows = [sw("p_init", "P_init (localized), object at X_init"),
            sw("p_star", "P* (placement), object at P*"),
            sw("transit", "transit"), sw("descent", "descent"), sw("release", "release"),
            sw("retract", "retract (2 cm beside descent)"), sw("flown", "flown path"), sw("gripper", "gripper")]
    return '<div style="font-size:12px;line-height:1.6">' + "<br>".join(rows) + "</div>"
