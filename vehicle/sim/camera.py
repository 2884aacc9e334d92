"""The simulated vehicle's RGB-D camera and the world it sees.

The world is the scene's meshes (pipeline.bench parts); what the vehicle releases is added to it as
a box at its rest position, so the next frame shows it and the next drop can land on it. Frames are
raycast with the bench renderer (open3d RaycastingScene) from the vehicle's true pose at the frame's
time, then the stereo sensor model (pipeline/bench/noise.py: noise growing with range squared,
holes, flying pixels) is applied. They are served over 127.0.0.1 TCP (vehicle/camera/wire.py), one
frame per request, so nothing renders while nobody looks.

The true camera pose goes into the frame's meta (`truth`) for tests and benchmarks; consumers must
place the frame with the vehicle's reported pose stream (vehicle/camera/scene.py)."""
from __future__ import annotations

import socket
import threading
from typing import Callable

import numpy as np

from pipeline.bench.noise import StereoNoiseModel
from pipeline.bench.render import Part, SceneRenderer, box
from pipeline.geometry import CameraIntrinsics

from ..camera.base import CameraFrame
from ..camera.wire import GRAB, encode_error, encode_frame
from .outcome import GroundModel

HELD_OBJECT_COLOR = (0.95, 0.8, 0.1)   # the sample task's battery yellow


def default_T_body_cam() -> np.ndarray:
    """A camera 10 cm to the body's right, pitched 45 deg down, looking right. The simulated vehicle
    holds yaw 0 (body forward = north), so it looks east: at the sample world's table from home.
    Body FLU -> cam OpenCV optical."""
    a = np.radians(45.0)
    z = np.array([0.0, -np.cos(a), -np.sin(a)])   # optical axis: right and down
    x = np.array([-1.0, 0.0, 0.0])                # image right: the body's back when looking right
    y = np.cross(z, x)                            # image down
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, (0.0, -0.10, -0.05)
    return T


def world_parts(name: str) -> list[Part]:
    if name == "sample":
        from pipeline.bench.sample import sample_scene_parts
        return sample_scene_parts()
    if name == "empty":
        return [box("floor", (-3, -3, -0.02), (4, 3, 0.0), (0.45, 0.45, 0.47))]
    raise ValueError(f"unknown camera world {name!r}; known: sample, empty")


class SimWorld:
    """The meshes the camera sees; thread-safe (the vehicle adds, the camera renders)."""

    def __init__(self, parts: list[Part]):
        self._parts = list(parts)
        self._lock = threading.Lock()
        self._renderer: SceneRenderer | None = None

    @property
    def parts(self) -> list[Part]:
        with self._lock:
            return list(self._parts)

    def add_object(self, name: str, p_base_world, size_m, color=HELD_OBJECT_COLOR, yaw_deg: float = 0.0) -> Part:
        """A box standing on p_base_world (its bottom centre), turned yaw_deg about +z from how it was held."""
        x, y, z = (float(v) for v in p_base_world)
        sx, sy, sz = (float(v) for v in size_m)
        part = box(name, (x - sx / 2, y - sy / 2, z), (x + sx / 2, y + sy / 2, z + sz), color, role="placed")
        if yaw_deg:
            c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
            part.mesh.rotate(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), center=(x, y, z))
        with self._lock:
            self._parts.append(part)
            self._renderer = None   # rebuilt on the next frame (a few boxes: ~ms)
        return part

    def renderer(self) -> SceneRenderer:
        with self._lock:
            if self._renderer is None:
                self._renderer = SceneRenderer(list(self._parts))
            return self._renderer

    def ground_model(self, cell_m: float = 0.01, radius_m: float = 0.03) -> GroundModel:
        """Support surfaces for the drop: the first hit of a vertical ray per cell from above."""
        import open3d as o3d
        scene = self.renderer().scene
        bb = np.array([[np.asarray(p.mesh.get_min_bound()), np.asarray(p.mesh.get_max_bound())] for p in self.parts])
        lo, hi = bb[:, 0].min(0), bb[:, 1].max(0)
        xs = np.arange(lo[0], hi[0], cell_m) + cell_m / 2
        ys = np.arange(lo[1], hi[1], cell_m) + cell_m / 2
        gx, gy = np.meshgrid(xs, ys)
        n = gx.size
        rays = np.zeros((n, 6), np.float32)
        rays[:, 0], rays[:, 1], rays[:, 2], rays[:, 5] = gx.ravel(), gy.ravel(), hi[2] + 1.0, -1.0
        t = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
        hit = np.isfinite(t)
        p = np.stack([rays[hit, 0], rays[hit, 1], hi[2] + 1.0 - t[hit]], axis=1)
        return GroundModel(p, floor_z_world=0.0, radius_m=radius_m)


def render_fast(renderer: SceneRenderer, intr: CameraIntrinsics, T_world_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(colour uint8, depth_m float32) like SceneRenderer.render - the same raycasting scene, parts,
    light and Lambert shading - in float32 with one albedo gather instead of a mask per part, and
    without the part ids and normals the camera does not send: ~2x faster at 640x480, which is what
    keeps >= 5 frames/s on one loaded core (tests/vehicle/camera/test_sim_world.py checks it
    against render())."""
    ans, rays = renderer.cast(intr, T_world_cam)
    t_hit = ans["t_hit"].numpy()
    hit = np.isfinite(t_hit)
    t = np.where(hit, t_hit, np.float32(0.0))
    r = rays.numpy()
    d = r[..., 3:6]
    depth = (t * (d @ T_world_cam[:3, 2].astype(np.float32))).astype(np.float32)
    n_parts = len(renderer.parts)
    lut = renderer.part_lut(n_parts, np.int64)   # n_parts = background
    gids = ans["geometry_ids"].numpy().astype(np.int64)
    part = np.where(hit, lut[np.clip(gids, 0, len(lut) - 1)], n_parts)
    colors = np.array([p.color for p in renderer.parts] + [renderer.background], np.float32)
    albedo = colors[part]
    for i, p in enumerate(renderer.parts):
        if p.texture is not None:
            sel = part == i
            if sel.any():
                albedo[sel] = p.texture(r[sel, :3] + d[sel] * t[sel, None])
    n = ans["primitive_normals"].numpy()
    ld = renderer.light_dir.astype(np.float32)
    facing = np.where((n * d).sum(-1) > 0, np.float32(-1.0), np.float32(1.0))   # normals towards the camera
    lam = np.clip(facing * (n @ ld), 0.0, 1.0)
    amb = np.float32(renderer.ambient)
    shade = np.where(hit, amb + (1 - amb) * lam, np.float32(1.0))
    color = np.clip(albedo * shade[..., None] * np.float32(255.0), 0, 255).astype(np.uint8)
    return color, depth


class SimCameraRig:
    """Renders a frame of `world` from the pose that `true_pose()` gives: (t_s, T_world_body)."""

    def __init__(self, world: SimWorld, true_pose: Callable[[], tuple[float, np.ndarray]],
                 T_body_cam: np.ndarray, intrinsics: CameraIntrinsics,
                 noise: StereoNoiseModel | None = None, seed: int = 0):
        self.world, self.true_pose = world, true_pose
        self.T_body_cam = np.asarray(T_body_cam, float)
        self.intrinsics = intrinsics
        self.noise = StereoNoiseModel() if noise is None else noise
        self._rng = np.random.default_rng(seed)
        self._seq = 0
        self._lock = threading.Lock()

    def capture(self) -> CameraFrame:
        with self._lock:
            t_s, T_world_body = self.true_pose()
            T_world_cam = T_world_body @ self.T_body_cam
            color, depth = render_fast(self.world.renderer(), self.intrinsics, T_world_cam)
            depth = self.noise.apply(depth, self._rng, focal_px=self.intrinsics.fx, color=color)
            self._seq += 1
            return CameraFrame(color, depth, self.intrinsics, t_s, self._seq, "sim",
                               {"truth": {"T_world_cam": np.round(T_world_cam, 7).tolist(),
                                          "T_world_body": np.round(T_world_body, 7).tolist()}})


class CameraServer:
    """One frame per request byte, on 127.0.0.1:port (0: any free port; see .port)."""

    def __init__(self, rig: SimCameraRig, host: str = "127.0.0.1", port: int = 0):
        self.rig = rig
        self._srv = socket.create_server((host, port))
        self.port = self._srv.getsockname()[1]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._accept, name="sim-camera", daemon=True)

    def start(self) -> "CameraServer":
        self._thread.start()
        return self

    def _accept(self) -> None:
        self._srv.settimeout(0.2)
        while not self._stop.is_set():
            try:
                conn, _ = self._srv.accept()
            except (socket.timeout, OSError):
                continue
            threading.Thread(target=self._serve, args=(conn,), name="sim-camera-conn", daemon=True).start()

    def _serve(self, conn: socket.socket) -> None:
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        with conn:
            while not self._stop.is_set():
                try:
                    req = conn.recv(1)
                except OSError:
                    return
                if not req:
                    return
                try:
                    msg = encode_frame(self.rig.capture()) if req == GRAB else encode_error(f"unknown request {req!r}")
                except Exception as e:  # noqa: BLE001 - tell the consumer, keep the vehicle flying
                    msg = encode_error(f"render failed: {e!r}")
                try:
                    conn.sendall(msg)
                except OSError:
                    return

    def close(self) -> None:
        self._stop.set()
        self._srv.close()


class CameraProcess:
    """The camera in its own process: open3d's raycast holds the GIL, and rendering in the vehicle's
    process stalled its 50 Hz pose stream up to ~90 ms. The vehicle publishes its true pose into
    shared memory each physics step and queues what it releases; the child renders and serves."""

    def __init__(self, world_name: str, T_body_cam: np.ndarray, intrinsics: CameraIntrinsics,
                 noise: str = "stereo", port: int = 0, start_timeout_s: float = 20.0):
        import multiprocessing as mp
        ctx = mp.get_context("spawn")   # no fork of a process holding sockets and open3d state
        self._pose = ctx.Array("d", 17)   # t_s, then T_world_body row-major
        self._n_objects = ctx.Value("i", 0)
        self._objects = ctx.Queue()
        self._conn, child_conn = ctx.Pipe()
        self._proc = ctx.Process(target=_camera_main, name="sim-camera", daemon=True,
                                 args=(child_conn, self._pose, self._n_objects, self._objects, world_name,
                                       np.asarray(T_body_cam, float).tolist(), intrinsics.to_dict(), noise, port))
        self._proc.start()   # importing open3d and building the world in the child takes seconds: wait in wait_ready
        self._start_timeout_s = start_timeout_s
        self.T_body_cam = np.asarray(T_body_cam, float)
        self.port: int | None = None

    def wait_ready(self) -> int:
        """The camera's TCP port, once the child serves (RuntimeError if it failed or took too long)."""
        if self.port is not None:
            return self.port
        if not self._conn.poll(self._start_timeout_s):
            self.close()
            raise RuntimeError(f"the simulated camera did not start within {self._start_timeout_s:.0f} s")
        msg = self._conn.recv()
        if isinstance(msg, str):
            self.close()
            raise RuntimeError(f"the simulated camera failed to start: {msg}")
        self.port = int(msg)
        return self.port

    def publish_pose(self, t_s: float, T_world_body: np.ndarray) -> None:
        with self._pose.get_lock():
            self._pose[0] = t_s
            self._pose[1:] = np.asarray(T_world_body, float).ravel().tolist()

    def add_object(self, name: str, p_base_world, size_m, yaw_deg: float = 0.0) -> None:
        self._objects.put((name, [float(v) for v in p_base_world], [float(v) for v in size_m], float(yaw_deg)))
        with self._n_objects.get_lock():
            self._n_objects.value += 1

    def close(self) -> None:
        try:
            self._conn.send("stop")
        except OSError:
            pass
        self._proc.join(2.0)
        if self._proc.is_alive():
            self._proc.kill()


def _camera_main(conn, pose, n_objects, objects, world_name, T_body_cam, intr, noise, port) -> None:
    try:
        world = SimWorld(world_parts(world_name))
        added = 0

        def true_pose():
            nonlocal added
            while added < n_objects.value:   # released before this frame: it must be in it
                name, p, size, yaw = objects.get(timeout=2.0)
                world.add_object(name, p, size, yaw_deg=yaw)
                added += 1
            with pose.get_lock():
                v = list(pose)
            return v[0], np.asarray(v[1:]).reshape(4, 4)

        rig = SimCameraRig(world, true_pose, np.asarray(T_body_cam), CameraIntrinsics.from_dict(intr),
                           StereoNoiseModel() if noise == "stereo" else StereoNoiseModel.none())
        world.renderer()
        server = CameraServer(rig, port=port).start()
    except Exception as e:  # noqa: BLE001 - reported to the vehicle process, which reports it to the operator
        conn.send(repr(e))
        return
    conn.send(server.port)
    try:
        conn.recv()   # "stop", or EOF when the vehicle process is gone
    except (EOFError, OSError):
        pass
    server.close()
