"""The console's 3D view: a viser server (its own port, same process) showing the scene, the plan
and the live vehicle, embedded in the operator page with an <iframe> to `View3D.url()`.

What is drawn (node names, see `View3D.state()`):
  /scene/cloud        the scene depth as a coloured point cloud (<= ~150k points, float32)
  /scene/camera       the scene camera's frustum with its image, at T_world_cam
  /scene/collision    the planner's height map as columns (hidden; GUI checkbox "Collision geometry")
  /plan/...           P_init and P* (distinct colours + labels), the object cloud at X_init and at
                      P*, the trajectory coloured by phase, the release point
  /vehicle/...        the live vehicle (body box, arm, gripper point) and its flown path
  /click              where the last 3D click hit the scene

Clicks: viser sends a ray; the hit is cast here, on the server, against the triangulated scene
depth (open3d RaycastingScene), i.e. the surface the operator sees. The callback gets the hit
point in world and runs ON A VISER THREAD (a ThreadPoolExecutor worker), never on the caller's
asyncio loop: hand it over with `loop.call_soon_threadsafe`. `scene_pixel_of()` turns the hit
into the scene-image pixel that the override API takes.

Thread-safety: every public method may be called from any thread (one lock); viser's handle
updates are queued to its own loop. viser is imported lazily, so importing this module is cheap.
"""
from __future__ import annotations

import logging
import math
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

if TYPE_CHECKING:  # import-light: pipeline/viser/open3d only where used
    from pipeline.geometry import RGBDFrame
    from pipeline.place import PlacementResult
    from pipeline.scene_model import HeightMap

log = logging.getLogger(__name__)

# Colours (RGB uint8). Chosen apart from each other and from typical scene colours; the legend in
# the GUI panel and docs/view3d.md use the same table.
COLOURS: dict[str, tuple[int, int, int]] = {
    "p_init": (255, 200, 0),       # amber: where the localizer pointed (P_init, object at X_init)
    "p_star": (0, 210, 255),       # cyan: where the object will be placed (P*, object at P*)
    "transit": (110, 90, 255),     # violet-blue (plain blue is a common object colour)
    "descent": (255, 110, 0),      # orange
    "release": (235, 0, 235),      # magenta (the release dwell and the release point)
    "retract": (40, 200, 40),      # green
    "vehicle": (60, 60, 70),
    "gripper": (255, 30, 30),
    "flown": (255, 255, 255),
    "click": (255, 255, 255),
    "frustum": (30, 30, 30),
}
PHASES = ("transit", "descent", "release", "retract")
# Line widths in screen pixels (independent of zoom).
_WIDTH_PX = {"transit": 5.0, "descent": 6.0, "release": 6.0, "retract": 4.0}
# The retract climbs the descent's own vertical line, where it would be hidden: it is drawn this far
# beside it (the legend says so; the stored trajectory is unchanged).
RETRACT_BESIDE_M = 0.02
_PATH_CHUNK = 64          # flown-path segments per line node (only the last chunk is re-sent)
_PATH_MIN_STEP_M = 0.005  # flown path: skip samples closer than this to the previous one


@dataclass
class PlanView:
    """A plan as plain arrays, built from a live PlacementResult or from stored artefacts."""

    job_id: str
    revision: int
    p_init_world: np.ndarray | None = None            # (3,)
    p_star_world: np.ndarray | None = None            # (3,)
    object_at_init_world: np.ndarray | None = None    # (N, 3) object cloud moved to X_init
    object_at_star_world: np.ndarray | None = None    # (N, 3) object cloud at P*
    trajectory_p_world: np.ndarray | None = None      # (M, 3) gripper positions
    trajectory_phase: list[str] | None = None         # (M,) 'transit'|'descent'|'release'|'retract'
    release_p_world: np.ndarray | None = None          # (3,)
    status: str = "ok"                                 # the pipeline status (a label when not ok)
    message: str = ""

    def __post_init__(self) -> None:
        def point(a):
            if a is None:
                return None
            a = np.asarray(a, dtype=np.float64).reshape(-1)
            return a if a.shape == (3,) and np.all(np.isfinite(a)) else None

        def cloud(a):
            if a is None:
                return None
            a = np.asarray(a, dtype=np.float64).reshape(-1, 3)
            a = a[np.all(np.isfinite(a), axis=1)]
            return a if len(a) else None

        self.p_init_world = point(self.p_init_world)
        self.p_star_world = point(self.p_star_world)
        self.release_p_world = point(self.release_p_world)
        self.object_at_init_world = cloud(self.object_at_init_world)
        self.object_at_star_world = cloud(self.object_at_star_world)
        if self.trajectory_p_world is not None:
            tp = np.asarray(self.trajectory_p_world, dtype=np.float64).reshape(-1, 3)
            if not np.all(np.isfinite(tp)):
                raise ValueError("trajectory_p_world contains NaN or infinity")
            self.trajectory_p_world = tp
        if self.trajectory_phase is not None:
            self.trajectory_phase = [str(p) for p in self.trajectory_phase]
        if (self.trajectory_p_world is None) != (self.trajectory_phase is None) or (
                self.trajectory_p_world is not None and len(self.trajectory_p_world) != len(self.trajectory_phase)):
            raise ValueError("trajectory_p_world and trajectory_phase must both be given, with the same length")

    @classmethod
    def from_result(cls, job_id: str, revision: int, result: "PlacementResult") -> "PlanView":
        obj, rf = result.object, result.refinement
        at_init = at_star = None
        if obj is not None and result.p_init_world is not None:
            at_init = obj.p_world + obj.translation_to(result.p_init_world)
            if rf is not None:
                at_star = at_init + rf.offset_m
        traj = result.plan.trajectory if result.plan is not None else None
        return cls(job_id=job_id, revision=int(revision), p_init_world=result.p_init_world,
                   p_star_world=result.p_star_world, object_at_init_world=at_init, object_at_star_world=at_star,
                   trajectory_p_world=None if traj is None else traj.p_world,
                   trajectory_phase=None if traj is None else list(traj.phase),
                   release_p_world=None if traj is None else traj.release_p_world,
                   status=str(result.status), message=result.message)

    @classmethod
    def from_json(cls, job_id: str, revision: int, plan_json: dict, object_p_world: np.ndarray | None = None) -> "PlanView":
        """From a stored `PlacementResult.to_json()` and the object cloud where it was observed (the
        object PLY), which X_init and the refinement offset move."""
        def vec(v):
            return None if v is None else np.asarray(v, float)

        p_init, p_star = vec(plan_json.get("p_init_world")), vec(plan_json.get("p_star_world"))
        x_init = vec((plan_json.get("object") or {}).get("x_init_m"))
        offset = vec((plan_json.get("refinement") or {}).get("offset_m"))
        at_init = at_star = None
        if object_p_world is not None and x_init is not None:
            at_init = np.asarray(object_p_world, float).reshape(-1, 3) + x_init
            if offset is not None:
                at_star = at_init + offset
        pts = plan_json.get("trajectory") or []
        tp = np.array([p["p_world"] for p in pts], float) if pts else None
        ph = [str(p["phase"]) for p in pts] if pts else None
        return cls(job_id=job_id, revision=int(revision), p_init_world=p_init, p_star_world=p_star,
                   object_at_init_world=at_init, object_at_star_world=at_star, trajectory_p_world=tp,
                   trajectory_phase=ph, release_p_world=vec(plan_json.get("release_p_world")),
                   status=str(plan_json.get("status", "ok")), message=str(plan_json.get("message", "")))


def phase_segments(p_world: np.ndarray, phase: list[str]) -> dict[str, np.ndarray]:
    """Consecutive trajectory samples as (K, 2, 3) segments per phase (a segment takes the phase of
    its end sample, so each phase starts where the previous one ended: no gaps in the drawn path)."""
    p = np.asarray(p_world, np.float32)
    ph = np.asarray(phase)
    seg = np.stack([p[:-1], p[1:]], axis=1)
    out = {}
    for name in PHASES:
        sel = ph[1:] == name
        if np.any(sel):
            out[name] = seg[sel]
    return out


def _wxyz_from_R(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method, numerically safe)."""
    m = np.asarray(R, float)
    tr = np.trace(m)
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(max(1.0 + m[i, i] - m[j, j] - m[k, k], 1e-12))
        q = [0.0, 0.0, 0.0, 0.0]
        q[0] = (m[k, j] - m[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (m[j, i] + m[i, j]) / s
        q[1 + k] = (m[k, i] + m[i, k]) / s
    q = np.asarray(q)
    return q / np.linalg.norm(q)


def _height_colours(z: np.ndarray) -> np.ndarray:
    """Low = blue-grey, high = warm: a 3-stop ramp, so the columns read as a height map."""
    lo, hi = np.nanpercentile(z, 2), np.nanpercentile(z, 98)
    t = np.clip((z - lo) / max(hi - lo, 1e-6), 0, 1)[:, None]
    a, b, c = np.array([70, 90, 160.0]), np.array([120, 200, 140.0]), np.array([250, 200, 80.0])
    return np.where(t < 0.5, a + (b - a) * (t / 0.5), b + (c - b) * ((t - 0.5) / 0.5)).astype(np.uint8)


VIEW_FOV_RAD = math.radians(75.0)   # viser's default vertical field of view


def frame_camera(T_world_cam: np.ndarray, points_world: np.ndarray, radius_m: float = 0.0,
                 azimuth_deg: float = 40.0, elevation_deg: float = 38.0,
                 focus_world=None) -> tuple[np.ndarray, np.ndarray]:
    """A viewing pose (eye, look_at) that frames `points_world`: from behind the scene camera's
    heading, turned by azimuth_deg and raised by elevation_deg, so that the scene reads as the
    camera saw it while vertical motions (descent, retract) stay visible (a view from straight
    above or straight behind would flatten them)."""
    p = np.asarray(points_world, float).reshape(-1, 3)
    lo, hi = p.min(axis=0), p.max(axis=0)
    centre = (lo + hi) / 2 if focus_world is None else 0.4 * (lo + hi) / 2 + 0.6 * np.asarray(focus_world, float)
    r = max(float(np.linalg.norm(p - centre, axis=1).max()), radius_m, 0.2)
    fwd = np.asarray(T_world_cam, float)[:3, 2]
    back = -np.array([fwd[0], fwd[1], 0.0])
    back = back / np.linalg.norm(back) if np.linalg.norm(back) > 1e-6 else np.array([-1.0, 0.0, 0.0])
    a, e = math.radians(azimuth_deg), math.radians(elevation_deg)
    rot = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    direction = math.cos(e) * (rot @ back) + np.array([0.0, 0.0, math.sin(e)])
    dist = r / math.tan(VIEW_FOV_RAD / 2) * 1.1
    return centre + direction * dist, centre


def plan_focus_points(view: PlanView, transit_reach_m: float = 0.5) -> np.ndarray:
    """What the first picture of a plan must show: P_init, P*, the release, descent and retract,
    and the transit's last transit_reach_m (its far start may run off the picture: zooming out
    shows it, while framing it all would shrink the placement to a few pixels)."""
    pts = [q for q in (view.p_init_world, view.p_star_world, view.release_p_world) if q is not None]
    if view.trajectory_p_world is not None:
        tp, ph = view.trajectory_p_world, np.asarray(view.trajectory_phase)
        pts += list(tp[ph != "transit"])
        anchor = view.p_star_world if view.p_star_world is not None else tp[-1]
        near = tp[(ph == "transit") & (np.linalg.norm(tp[:, :2] - anchor[:2], axis=1) <= transit_reach_m)]
        pts += list(near)
    return np.stack(pts) if pts else np.zeros((1, 3))


@dataclass
class _Scene:
    scene_id: str
    frame: Any
    p_world: np.ndarray             # the drawn cloud (float32, world)
    grid_stride: int
    grid_valid: np.ndarray          # (h', w') bool, the sampled pixels kept
    grid_p_world: np.ndarray        # (h', w', 3) float32
    camera_from: np.ndarray
    look_at: np.ndarray
    n_collision_cells: int = 0
    raycaster: Any = None           # open3d RaycastingScene, built on first use
    n_triangles: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)


_SERVE_PATCH_LOCK = threading.Lock()
UPSTREAM_SECRET_HEADER = "X-Aermani-View3d-Secret"


@contextmanager
def only_with_secret(secret: str):
    """While a ViserServer is constructed inside this block, its listening socket answers only
    WebSocket upgrades that carry `secret` in UPSTREAM_SECRET_HEADER; every other request (viser's
    own page included) gets 403. viser offers no hook for this, so the websockets `serve` it calls
    is wrapped for the duration of the construction (viser binds before its constructor returns);
    the lock keeps two constructions from interleaving. tests/server/test_view3d_door.py checks
    that the guard holds with the pinned viser/websockets versions."""
    import hmac
    from http import HTTPStatus

    import websockets.asyncio.server as ws_server

    original = ws_server.serve

    def guarded_serve(handler, *args, process_request=None, **kwargs):
        def check(connection, request):
            given = request.headers.get(UPSTREAM_SECRET_HEADER, "")
            if request.headers.get("Upgrade", "").lower() != "websocket" or not hmac.compare_digest(
                    given.encode(), secret.encode()):
                return connection.respond(HTTPStatus.FORBIDDEN, "the 3D view is reached through the console\n")
            return process_request(connection, request) if process_request is not None else None
        return original(handler, *args, process_request=check, **kwargs)

    with _SERVE_PATCH_LOCK:
        ws_server.serve = guarded_serve
        try:
            yield
        finally:
            ws_server.serve = original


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
        self._nodes: dict[str, Any] = {}          # name -> viser handle, what is drawn now
        self._scene: _Scene | None = None
        self._scene_cache: dict[str, _Scene] = {}  # scene_id -> prepared arrays (not re-sent while shown)
        self._plan: PlanView | None = None
        self._plan_shown_at: float | None = None
        self._camera: tuple[np.ndarray, np.ndarray] | None = None
        self._framed_job: str | None = None
        self._callbacks: list[Callable[[np.ndarray], None]] = []
        self._click_registered = False
        self._last_click: np.ndarray | None = None
        self._n_clicks = 0
        self._vehicle: dict[str, Any] | None = None
        self._path_points: list[np.ndarray] = []   # flown gripper path (world), decimated
        self._path_chunks: list[Any] = []
        self._path_chunk_start = 0
        self._stopped = False
        self._scene_sends = 0
        gui = self._server.gui
        gui.configure_theme(control_width="small", show_logo=False, show_share_button=False)
        self._legend = gui.add_html(self._legend_html(), order=0)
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
    def _prepare_scene(self, scene_id: str, frame: "RGBDFrame") -> _Scene:
        from pipeline.geometry import back_project, transform_points
        from pipeline.scene_model import filter_flying_pixels

        h, w = frame.depth_m.shape
        n_valid = int(np.count_nonzero(np.isfinite(frame.depth_m) & (frame.depth_m > 0)))
        stride = max(1, int(math.ceil(math.sqrt(max(n_valid, 1) / self._max_points))))
        keep = filter_flying_pixels(frame.depth_m, 0.03, 0.03)[::stride, ::stride]
        d = frame.depth_m[::stride, ::stride]
        vv, uu = np.mgrid[0:h:stride, 0:w:stride]
        p_cam = back_project(uu.ravel(), vv.ravel(), np.nan_to_num(d, nan=0.0).ravel(), frame.intrinsics)
        grid = transform_points(frame.T_world_cam, p_cam).reshape(d.shape + (3,)).astype(np.float32)
        p = grid[keep]
        dm = d[keep]
        dist = float(np.median(dm)) if dm.size else 2.0
        target = frame.T_world_cam[:3, 3] + frame.T_world_cam[:3, 2] * dist
        eye, look = frame_camera(frame.T_world_cam, np.stack([target]), radius_m=0.55 * dist)
        return _Scene(scene_id=scene_id, frame=frame, p_world=p, grid_stride=stride, grid_valid=keep,
                      grid_p_world=grid, camera_from=eye, look_at=look)

    def show_scene(self, scene_id: str, frame: "RGBDFrame", scene_model: "HeightMap | None" = None) -> None:
        """Draw the scene (cloud, camera frustum with its image, hidden collision geometry) and point
        the open tabs' cameras at it. Re-showing the shown scene_id sends nothing."""
        with self._lock:
            if self._scene is not None and self._scene.scene_id == scene_id:
                return
            sc = self._scene_cache.get(scene_id)
            if sc is None:
                sc = self._prepare_scene(scene_id, frame)
                self._scene_cache.pop(scene_id, None)
                self._scene_cache[scene_id] = sc
                while len(self._scene_cache) > 4:   # a few kept: each holds ~2-4 MB of arrays
                    self._scene_cache.pop(next(iter(self._scene_cache)))
            if scene_model is None:
                from pipeline.scene_model import build_scene_model
                scene_model = build_scene_model(frame)
            s = self._server.scene
            with self._server.atomic():
                self._remove_prefix("/scene")
                self._remove_prefix("/click")
                cols = frame.color[::sc.grid_stride, ::sc.grid_stride][sc.grid_valid]
                f = frame.intrinsics
                # point size ~1.6x the sample spacing at the median depth: a closed surface, not dust
                spacing = float(np.median(frame.depth_m[np.isfinite(frame.depth_m) & (frame.depth_m > 0)])) * sc.grid_stride / f.fx
                self._nodes["/scene"] = s.add_frame("/scene", show_axes=False)
                self._nodes["/scene/cloud"] = s.add_point_cloud(
                    "/scene/cloud", sc.p_world, cols, point_size=max(1.6 * spacing, 0.002), precision="float32",
                    point_shape="square", point_shading="flat")
                img = frame.color
                if img.shape[1] > 480:  # the frustum's picture needs no full resolution
                    import cv2
                    k = 480 / img.shape[1]
                    img = cv2.resize(img, (480, max(1, round(img.shape[0] * k))), interpolation=cv2.INTER_AREA)
                T = frame.T_world_cam
                self._nodes["/scene/camera"] = s.add_camera_frustum(
                    "/scene/camera", fov=2 * math.atan2(f.height / 2, f.fy), aspect=f.width / f.height,
                    scale=0.10, image=img, jpeg_quality=80, color=COLOURS["frustum"], thickness=2.0,
                    thickness_units="screen", wxyz=_wxyz_from_R(T[:3, :3]), position=T[:3, 3])
                self._nodes["/scene/camera/label"] = s.add_label(
                    "/scene/camera/label", "scene camera", position=(0.0, -0.02, 0.0), anchor="bottom-center",
                    font_screen_scale=0.8)
                sc.n_collision_cells = self._add_collision(scene_model)
                self._scene = sc
                self._scene_sends += 1
                self._set_camera(sc.camera_from, sc.look_at)
                self._framed_job = None   # the next plan on this scene is framed again
            self._apply_collision_visibility()

    def _set_camera(self, eye, look_at) -> None:
        """New tabs start here ("Reset view" too); open tabs are moved (the view follows the job)."""
        self._camera = (np.asarray(eye, float), np.asarray(look_at, float))
        ic = self._server.initial_camera
        ic.position, ic.look_at, ic.up = self._camera[0], self._camera[1], (0.0, 0.0, 1.0)
        for client in self._server.get_clients().values():
            with client.atomic():
                client.camera.up_direction = (0.0, 0.0, 1.0)
                client.camera.position = self._camera[0]
                client.camera.look_at = self._camera[1]

    def _add_collision(self, hm: "HeightMap", max_cells: int = 20_000) -> int:
        """The height map as one column per (pooled) cell, from the lowest surface up to the cell's
        height: what the planner's vertical-clearance checks see. Pooled with max (conservative)."""
        hgt = hm.height
        n_known = int(np.count_nonzero(np.isfinite(hgt)))
        pool = max(1, int(math.ceil(math.sqrt(max(n_known, 1) / max_cells))))
        ny, nx = hgt.shape
        filled = np.where(np.isfinite(hgt), hgt, -np.inf)
        filled = np.pad(filled, ((0, -ny % pool), (0, -nx % pool)), constant_values=-np.inf)
        pooled = filled.reshape(filled.shape[0] // pool, pool, filled.shape[1] // pool, pool).max(axis=(1, 3))
        iy, ix = np.nonzero(np.isfinite(pooled))
        if len(iy) == 0:
            return 0
        z = pooled[iy, ix].astype(np.float64)
        cell = hm.cell_m * pool
        z0 = float(np.min(z)) - 0.01
        centres = np.stack([hm.x0 + (ix + 0.5) * cell, hm.y0 + (iy + 0.5) * cell, np.full(len(z), z0)], axis=1)
        scales = np.stack([np.full(len(z), cell), np.full(len(z), cell), np.maximum(z - z0, 1e-3)], axis=1)
        v = np.array([[x, y, zz] for zz in (0.0, 1.0) for y in (-0.5, 0.5) for x in (-0.5, 0.5)], np.float32)
        faces = np.array([[0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6], [0, 1, 4], [1, 5, 4],
                          [2, 6, 3], [3, 6, 7], [0, 4, 2], [2, 4, 6], [1, 3, 5], [3, 7, 5]], np.uint32)
        wxyz = np.tile(np.array([1.0, 0, 0, 0], np.float32), (len(z), 1))
        self._nodes["/scene/collision"] = self._server.scene.add_batched_meshes_simple(
            "/scene/collision", v, faces, batched_wxyzs=wxyz, batched_positions=centres.astype(np.float32),
            batched_scales=scales.astype(np.float32), batched_colors=_height_colours(z), opacity=0.85,
            flat_shading=True, lod="off", cast_shadow=False, receive_shadow=False, visible=False)
        return int(len(z))

    def _apply_collision_visibility(self) -> None:
        with self._lock:
            h = self._nodes.get("/scene/collision")
            if h is not None:
                on = bool(self._collision_box.value)
                h.visible = on
                cloud = self._nodes.get("/scene/cloud")
                if cloud is not None:  # the columns would hide inside the cloud otherwise
                    cloud.visible = not on

    def set_collision_visible(self, visible: bool) -> None:
        """Same as ticking the "Collision geometry" checkbox (it follows)."""
        self._collision_box.value = bool(visible)
        self._apply_collision_visibility()

    # ---------------------------------------------------------------- plan
    def show_plan(self, view: PlanView | None) -> None:
        """Replace the drawn plan with `view` (None clears it). All of it reaches a tab at once.

        The plan's nodes are made once and then updated in place (points, positions, texts,
        visibility): a new node costs the browser a shader/geometry set-up (hundreds of ms under
        software WebGL) where an update costs a buffer upload."""
        s = self._server.scene
        with self._lock, self._server.atomic():
            # the camera frames a job's plan once: not again for its revisions, nor after a clear
            new_job = view is not None and view.job_id != self._framed_job
            self._plan = view
            self._plan_shown_at = time.time()
            root = self._nodes.get("/plan")
            if root is None:
                root = self._nodes["/plan"] = s.add_frame("/plan", show_axes=False, visible=view is not None)
            if view is None:
                if root.visible:
                    root.visible = False
                return
            used: set[str] = {"/plan"}
            if new_job and self._scene is not None:  # a new job: frame its plan; revisions keep the operator's view
                self._framed_job = view.job_id
                self._set_camera(*frame_camera(self._scene.frame.T_world_cam, plan_focus_points(view),
                                               radius_m=0.35, focus_world=view.p_star_world))
            rev = f" (rev {view.revision})"
            for key, pts in (("p_init", view.object_at_init_world), ("p_star", view.object_at_star_world)):
                if pts is not None:
                    name = f"/plan/object_at_{'init' if key == 'p_init' else 'star'}"
                    used.add(name)
                    self._upsert(name, lambda n=name, p=pts, c=COLOURS[key]: s.add_point_cloud(
                        n, p.astype(np.float32), c, point_size=0.006, precision="float32", point_shape="circle",
                        point_shading="flat"), points=pts.astype(np.float32))
            same = (view.p_init_world is not None and view.p_star_world is not None
                    and np.linalg.norm(view.p_star_world - view.p_init_world) < 0.01)
            if view.p_init_world is not None:  # drawn under P* when they coincide: one label says so
                used |= self._marker("/plan/p_init", view.p_init_world, COLOURS["p_init"], 0.016,
                                     None if same else "P_init" + rev, "bottom-right")
            if view.p_star_world is not None:
                used |= self._marker("/plan/p_star", view.p_star_world, COLOURS["p_star"], 0.018,
                                     ("P* = P_init" if same else "P*") + rev, "top-left")
            if view.p_init_world is not None and view.p_star_world is not None and \
                    np.linalg.norm(view.p_star_world - view.p_init_world) > 0.005:
                # how far refinement moved the point: a thin line P_init -> P*
                seg = np.stack([view.p_init_world, view.p_star_world])[None].astype(np.float32)
                used.add("/plan/refine_offset")
                self._upsert("/plan/refine_offset", lambda: s.add_line_segments(
                    "/plan/refine_offset", seg, (255, 255, 255), thickness=2.0, thickness_units="screen"), points=seg)
            if view.trajectory_p_world is not None and len(view.trajectory_p_world) >= 2:
                segs = phase_segments(view.trajectory_p_world, view.trajectory_phase)
                if "retract" in segs:  # it climbs the descent's own line: drawn beside it, or it hides
                    segs["retract"] = segs["retract"] + self._beside_offset()
                for ph, seg in segs.items():
                    name = f"/plan/trajectory/{ph}"
                    used.add(name)
                    self._upsert(name, lambda n=name, g=seg, c=COLOURS[ph], w=_WIDTH_PX[ph]: s.add_line_segments(
                        n, g, c, thickness=w, thickness_units="screen"), points=seg)
                start = view.trajectory_p_world[0]
                used.add("/plan/start")
                self._upsert("/plan/start", lambda: s.add_icosphere(
                    "/plan/start", radius=0.012, color=COLOURS["transit"], position=start, subdivisions=2,
                    material="toon3"), position=start)
            if view.release_p_world is not None:
                used |= self._marker("/plan/release", view.release_p_world, COLOURS["release"], 0.014, "release",
                                     "bottom-left", label_dz=0.05)
            if view.status != "ok":
                at = view.p_star_world if view.p_star_world is not None else view.p_init_world
                if at is not None:
                    text, pos = f"{view.status}: {view.message}"[:160], at + [0, 0, 0.08]
                    used.add("/plan/status")
                    self._upsert("/plan/status", lambda: s.add_label(
                        "/plan/status", text, position=pos, anchor="bottom-center"), text=text, position=pos)
            for name, h in self._nodes.items():
                if name.startswith("/plan") and name not in used and h.visible:
                    h.visible = False
            if not root.visible:
                root.visible = True

    def _upsert(self, name: str, make: Callable[[], Any], **props) -> Any:
        """The node `name`: made by `make()` the first time, else updated with `props` and shown."""
        h = self._nodes.get(name)
        if h is None:
            h = self._nodes[name] = make()
            return h
        for k, v in props.items():
            setattr(h, k, v)
        if not h.visible:
            h.visible = True
        return h

    def _beside_offset(self) -> np.ndarray:
        """RETRACT_BESIDE_M sideways as seen from the default view (so descent and retract read as
        two parallel lines, down and up)."""
        if self._camera is None:
            return np.array([RETRACT_BESIDE_M, 0.0, 0.0], np.float32)
        d = self._camera[1] - self._camera[0]
        side = np.array([-d[1], d[0], 0.0])
        n = np.linalg.norm(side)
        side = side / n if n > 1e-9 else np.array([1.0, 0.0, 0.0])
        return (side * RETRACT_BESIDE_M).astype(np.float32)

    def _marker(self, name: str, p, colour, radius: float, text: str | None, anchor: str,
                label_dz: float = 0.0) -> set[str]:
        s = self._server.scene
        p = np.asarray(p, float)
        self._upsert(name, lambda: s.add_icosphere(name, radius=radius, color=colour, position=p, subdivisions=2,
                                                   material="toon3"), position=p)
        if text is None:
            return {name}
        lp = (0.0, 0.0, radius * 1.5 + label_dz)
        self._upsert(name + "/label", lambda: s.add_label(name + "/label", text, position=lp, anchor=anchor,
                                                          font_screen_scale=0.9), text=text)
        return {name, name + "/label"}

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
                self._nodes["/vehicle"] = s.add_frame("/vehicle", show_axes=False)
                self._nodes["/vehicle/body"] = s.add_box(
                    "/vehicle/body", color=COLOURS["vehicle"], dimensions=(0.30, 0.30, 0.08), position=pb)
                self._nodes["/vehicle/gripper"] = s.add_icosphere(
                    "/vehicle/gripper", radius=0.015, color=COLOURS["gripper"], position=pg, subdivisions=2)
                self._nodes["/vehicle/arm"] = s.add_line_segments(
                    "/vehicle/arm", np.stack([pb, pg])[None].astype(np.float32), COLOURS["vehicle"],
                    thickness=3.0, thickness_units="screen")
                self._vehicle = {}
            else:
                self._nodes["/vehicle/body"].position = pb
                self._nodes["/vehicle/gripper"].position = pg
                self._nodes["/vehicle/arm"].points = np.stack([pb, pg])[None].astype(np.float32)
            self._vehicle.update(p_body_world=pb, p_gripper_world=pg, t=time.time())
            if not self._path_points or np.linalg.norm(pg - self._path_points[-1]) >= _PATH_MIN_STEP_M:
                self._path_points.append(pg)
                self._extend_path()

    def _extend_path(self) -> None:
        pts = self._path_points
        if len(pts) < 2:
            return
        n_seg = len(pts) - 1 - self._path_chunk_start
        if n_seg > _PATH_CHUNK:  # close the chunk; a new one starts at its last point
            self._path_chunk_start += _PATH_CHUNK
            n_seg -= _PATH_CHUNK
            self._path_chunks.append(None)
        if not self._path_chunks:
            self._path_chunks.append(None)
        p = np.asarray(pts[self._path_chunk_start:], np.float32)
        seg = np.stack([p[:-1], p[1:]], axis=1)
        i = len(self._path_chunks) - 1
        name = f"/vehicle/path/{i:04d}"
        h = self._path_chunks[i]
        if h is None:
            h = self._server.scene.add_line_segments(name, seg, COLOURS["flown"], thickness=3.0,
                                                     thickness_units="screen")
            self._path_chunks[i] = h
            self._nodes[name] = h
        else:
            h.points = seg
            h.colors = np.broadcast_to(np.asarray(COLOURS["flown"], np.uint8), seg.shape).copy()

    def clear_flight(self) -> None:
        with self._lock, self._server.atomic():
            self._remove_prefix("/vehicle")
            self._vehicle = None
            self._path_points = []
            self._path_chunks = []
            self._path_chunk_start = 0

    # ---------------------------------------------------------------- clicks
    def on_scene_click(self, callback: Callable[[np.ndarray], None]) -> None:
        """Call `callback(p_world)` (shape (3,), float64) when a click in the 3D view hits the scene.

        The callback runs on a viser worker thread, not on any asyncio loop: from an async app, hand
        the point over with `loop.call_soon_threadsafe(...)`. Clicks that hit nothing are ignored."""
        with self._lock:
            self._callbacks.append(callback)
            if not self._click_registered:
                self._click_registered = True
                self._server.scene.on_click(modifier=self._click_modifier)(self._on_viser_click)

    def enable_clicks(self) -> None:
        """Make viser's client send scene clicks without acting on any that reach viser itself: the
        console's door takes clicks out of the relayed stream and calls handle_click_ray with the
        session that clicked, so a click that arrives here came around the door and changes nothing."""
        with self._lock:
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
            self._last_click = hit
            self._n_clicks += 1
            self._nodes["/click"] = self._server.scene.add_icosphere(
                "/click", radius=0.01, color=COLOURS["click"], position=hit, subdivisions=1)
            callbacks = list(self._callbacks)
        for cb in callbacks:
            try:
                cb(hit.copy())
            except Exception:  # one failing listener must not silence the others or viser's thread
                log.exception("3D view click callback failed")
        return hit

    def _raycaster(self, sc: _Scene):
        with sc.lock:
            if sc.raycaster is None:
                import open3d as o3d

                g, ok = sc.grid_p_world, sc.grid_valid
                hh, ww = ok.shape
                idx = np.arange(hh * ww, dtype=np.int64).reshape(hh, ww)
                a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, :-1], idx[1:, 1:]
                qa, qb, qc, qd = ok[:-1, :-1], ok[:-1, 1:], ok[1:, :-1], ok[1:, 1:]
                # two triangles per grid quad, only between kept (non-edge) samples: no skins
                # spanning depth discontinuities
                t1 = np.stack([a, c, b], -1)[qa & qc & qb]
                t2 = np.stack([b, c, d], -1)[qb & qc & qd]
                tri = np.concatenate([t1, t2]).astype(np.uint32)
                rc = o3d.t.geometry.RaycastingScene()
                if len(tri):
                    rc.add_triangles(o3d.core.Tensor(g.reshape(-1, 3).astype(np.float32)), o3d.core.Tensor(tri))
                sc.raycaster, sc.n_triangles = rc, int(len(tri))
            return sc.raycaster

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
        d = d / n
        import open3d as o3d

        rc = self._raycaster(sc)
        if sc.n_triangles == 0:
            return None
        ans = rc.cast_rays(o3d.core.Tensor(np.concatenate([o, d])[None].astype(np.float32)))
        t = float(ans["t_hit"].numpy()[0])
        if not np.isfinite(t):
            return None
        return o + t * d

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
    def _remove_prefix(self, prefix: str) -> None:
        names = [n for n in self._nodes if n == prefix or n.startswith(prefix + "/")]
        for n in sorted(names, key=len, reverse=True):
            h = self._nodes.pop(n)
            try:
                h.remove()
            except Exception:  # already gone with its parent
                pass

    def _shown(self, name: str) -> bool:
        parts = name.strip("/").split("/")
        for i in range(1, len(parts) + 1):
            h = self._nodes.get("/" + "/".join(parts[:i]))
            if h is not None and not h.visible:
                return False
        return True

    def state(self) -> dict[str, Any]:
        """What is drawn now (for tests and the page's fallback when WebGL is missing)."""
        with self._lock:
            sc, pv, veh = self._scene, self._plan, self._vehicle
            nodes = {n: {"visible": bool(h.visible), "shown": self._shown(n)} for n, h in sorted(self._nodes.items())}
            path = np.asarray(self._path_points) if self._path_points else np.zeros((0, 3))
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
                "vehicle": None if veh is None else {"p_body_world": veh["p_body_world"].round(4).tolist(),
                                                     "p_gripper_world": veh["p_gripper_world"].round(4).tolist()},
                "flown_path_points": int(len(path)),
                "flown_path_length_m": float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum()) if len(path) > 1 else 0.0,
                "last_click_world": None if self._last_click is None else self._last_click.round(4).tolist(),
                "n_clicks": self._n_clicks,
            }

    @staticmethod
    def _legend_html() -> str:
        def sw(key, text):
            r, g, b = COLOURS[key]
            return (f'<span style="display:inline-block;width:12px;height:12px;background:rgb({r},{g},{b});'
                    f'border:1px solid #555;margin-right:4px;vertical-align:middle"></span>{text}')
        rows = [sw("p_init", "P_init (localized), object at X_init"),
                sw("p_star", "P* (placement), object at P*"),
                sw("transit", "transit"), sw("descent", "descent"), sw("release", "release"),
                sw("retract", "retract (2 cm beside descent)"), sw("flown", "flown path"), sw("gripper", "gripper")]
        return '<div style="font-size:12px;line-height:1.6">' + "<br>".join(rows) + "</div>"
