"""The console: what lives as long as the process (store, scene library, vehicle link, job engine,
3D view and its door), started before the app serves and stopped after."""
from __future__ import annotations

import asyncio
import logging
from concurrent.futures import ThreadPoolExecutor

from .domain_errors import DomainError
from .hub import EventHub
from .jobs import JobEngine
from .procs import CpuProcesses
from .scenes import SceneLibrary
from .settings import ServerSettings
from .store import AsyncStore, open_store
from .tasks import TaskRunner
from .vehicle_link import SimChild, VehicleManager
from .view_bridge import ViewBridge

log = logging.getLogger("aermani.console")


def package_version() -> str:
    """The installed distribution's version (pyproject.toml), one source for the API and the CLI."""
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version("aermani-place")
    except PackageNotFoundError:   # run from a source tree that was never installed
        return "0+unknown"


class Console:
    """Everything the routes reach (through the typed dependencies of server/deps.py)."""

    engine: JobEngine
    store: AsyncStore
    scenes: SceneLibrary
    vehicle: VehicleManager

    def __init__(self, settings: ServerSettings):
        self.settings = settings
        self.token = settings.ensure_token()
        self.read_token = settings.ensure_read_token()
        self.version = package_version()
        self.door = None       # the 3D view's one door (server/view3d_door.py), when the view runs
        self.hub = EventHub()
        self.loop: asyncio.AbstractEventLoop | None = None
        self.sim: SimChild | None = None
        self.view = None
        self.bridge: ViewBridge | None = None
        self.announce = None    # set by `serve`: prints the URL once everything is up

    async def start(self) -> None:
        s = self.settings
        self.loop = asyncio.get_running_loop()
        # One small pool for every CPU-bound thread (backends' image decoding and marker detection
        # via to_thread, and the engine's ground..plan stages): more threads than cores only
        # queue the event loop behind them for the GIL, and the API must answer while jobs compute.
        self.cpu_pool = ThreadPoolExecutor(max_workers=s.cpu_workers, thread_name_prefix="cpu")
        self.loop.set_default_executor(self.cpu_pool)
        # The backends' answers (decode + marker detection, the largest CPU cost of a model job) go to
        # worker processes: in threads, 20 answers at once held the GIL against the event loop
        # (GET p99 90-160 ms); warmed now so the first job does not pay the imports.
        self.cpu_procs = CpuProcesses(s.cpu_workers) if s.cpu_processes else None
        if self.cpu_procs is not None:
            await asyncio.to_thread(self.cpu_procs.warm)
        self.hub.bind(self.loop)
        s.data_dir.mkdir(parents=True, exist_ok=True)
        if s.demo:
            from .demo import ensure_demo_library
            await asyncio.to_thread(ensure_demo_library, s.scenes_path)
        self.scenes = SceneLibrary(s.scenes_path, s.max_image_megapixels)
        self.store = AsyncStore(open_store(s.db_url))
        from .vehicle_profile import load_console_profile
        # a bad profile stops the start here, naming the field: nothing connects or arms
        self.vehicle = VehicleManager(self.hub, s.abort_action, is_simulated=s.demo,
                                      profile=load_console_profile(s.vehicle_profile, s.demo))
        from .moves import Moves
        self.moves = self.vehicle.moves = Moves(self.vehicle, self.hub)   # go to a viewpoint, confirmed like a plan
        self.camera = self._make_camera()
        upstream_secret = self._start_view()
        self.engine = JobEngine(self.store, self.scenes, self.vehicle, self.hub, s.data_dir, s.model_concurrency,
                                s.cpu_workers, simulated_drop=s.demo, cpu_pool=self.cpu_pool, cpu_procs=self.cpu_procs)
        # a recording is not what the vehicle sees now: no look before / after a flight with it
        self.engine.camera = None if s.camera_recording is not None else self.camera
        if self.view is not None:
            from .view3d_door import View3DDoor
            self.bridge = ViewBridge(self.engine, self.scenes, self.view)
            self.engine.view = self.bridge
            self.vehicle.add_listener(self._vehicle_to_view)   # the vehicle drawn before any job flies
            self.view.enable_clicks()     # the client sends clicks; the door takes them out of the stream
            if self.vehicle.profile is not None:   # the fence the console flies with, in the scene's world
                self.view.show_fence(self.vehicle.profile.geofence.edges_world())
            self.door = View3DDoor(self.view.port, upstream_secret, self.bridge.on_click_ray, s.allowed_origins)
        # a step without a scene captures one with the camera, where this console has it
        self.tasks = TaskRunner(self.store, self.engine, self.hub,
                                capture=self._task_capture if getattr(self, "camera", None) is not None else None)
        interrupted = await self.engine.recover() + await self.tasks.recover()
        if interrupted:
            log.warning("interrupted at restart (not resumed): %s", ", ".join(interrupted))
        await self._connect_vehicle()
        if self.announce is not None:
            self.announce()

    async def _task_capture(self, label: str) -> str:
        """A task step's scene from the camera, stored as POST /scenes/capture stores one (the camera's
        modules: server/camera.py, server/captures.py); returns the scene's id."""
        from .captures import store_capture
        frame, cap = await asyncio.to_thread(self.camera.capture)
        return await asyncio.to_thread(store_capture, self.scenes, cap, camera_id=self.camera.camera_id, label=label,
                                       object_scene_id=self.held_object_scene(), purpose="task")

    def _make_camera(self):
        s = self.settings
        if s.camera_recording is not None:   # placed with the recording's own poses
            from .camera_recording import RecordingCamera
            return RecordingCamera(s.camera_recording, s.camera_intrinsics, self.vehicle.profile)
        from .camera import ConsoleCamera
        # the profile's camera, placed with the vehicle link's own pose stream (the demo: the sim's)
        return ConsoleCamera(self.vehicle.profile, self.vehicle.poses, s.camera_options)

    def _start_view(self) -> str | None:
        """The viser view on loopback, answering only the console's relay; returns the relay's secret."""
        s = self.settings
        if not s.view3d:
            return None
        try:
            import secrets

            from .view3d import View3D
            # loopback only, and only for the console's relay (the secret): the browser comes in
            # through /view3d/ on the console's own origin, with a ticket
            upstream_secret = secrets.token_urlsafe(32)
            self.view = View3D(host="127.0.0.1", port=s.view3d_port, max_scene_points=s.view3d_max_points,
                               upstream_secret=upstream_secret)
            return upstream_secret
        except Exception as e:  # noqa: BLE001 - the console works without the 3D view
            log.warning("3D view disabled: %s", e)
            self.view = None
            return None

    async def _connect_vehicle(self) -> None:
        s = self.settings
        url = None
        if s.demo:
            self.sim = await asyncio.to_thread(SimChild(s.data_dir, s.demo_vehicle_port,
                                                        camera=self.camera.configured and
                                                        s.camera_recording is None).start)
            url = self.sim.url
            if self.sim.camera_port is not None:
                self.camera.attach(port=self.sim.camera_port)
        elif s.vehicle_url:
            url = s.vehicle_url
        if url:
            try:
                await self.vehicle.connect(url, simulated=s.demo, keep_trying=True)
            except DomainError as e:
                log.warning("vehicle not connected at start: %s", e.detail)

    def _vehicle_to_view(self, d: dict) -> None:
        from .moves import is_move
        holder = self.vehicle.holder_job_id
        if d["kind"] == "position" and (holder is None or is_move(holder)) and self.bridge is not None:
            self.bridge.vehicle_moved(d["p_body_world"], d["p_gripper_world"])

    def held_object_scene(self) -> str | None:
        """The scene whose held-object view a capture takes (the demo: the sample task's battery)."""
        sid = self.settings.held_object_scene or ("demo-sample" if self.settings.demo else None)
        return sid if sid is not None and self.scenes.exists(sid) else None

    async def stop(self) -> None:
        self.hub.close_all()
        await self.tasks.shutdown()
        await self.engine.shutdown()
        await self.moves.shutdown()
        await self.vehicle.close()
        if getattr(self, "camera", None) is not None:
            self.camera.close()   # a socket's close: no thread needed (the pool may be gone at shutdown)
        if self.sim is not None:
            await asyncio.to_thread(self.sim.stop)
        if self.view is not None:
            try:
                self.view.stop()
            except Exception:  # noqa: BLE001
                pass
        self.store.close()
        if self.cpu_procs is not None:
            self.cpu_procs.shutdown()
        self.cpu_pool.shutdown(wait=False, cancel_futures=True)

    def view_url(self) -> str | None:
        """Where the 3D view is: a path on the console's own origin (the page adds a ticket)."""
        return None if self.door is None else "/view3d/"
