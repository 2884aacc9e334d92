"""The cameras: sampling the scene camera, the checks that P_GT is usable from it, the noisy RGB-D
frames, and the held object's own view on a pedestal."""
from __future__ import annotations

import numpy as np
import open3d as o3d

from ...geometry import CameraIntrinsics, RGBDFrame, look_at
from ...task import ObjectObservation
from ..noise import StereoNoiseModel
from ..render import SceneRenderer, box
from ..shapes import half_extents_xy, pedestal_scene, textured_cylinder
from .config import GenConfig

def _cast(scene: o3d.t.geometry.RaycastingScene, origins: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    rays = np.concatenate([origins, dirs], axis=1).astype(np.float32)
    return scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()


def footprint_probe(p: np.ndarray, shape: str, size, scale: float, yaw_deg: float | None = None) -> np.ndarray:
    hx, hy = half_extents_xy(shape, size)
    offs = [(0, 0)] + [(sx * hx * scale, sy * hy * scale) for sx in (-1, 1) for sy in (-1, 1)]
    if yaw_deg is not None:   # the footprint turned about its centre (orientation tasks)
        c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
        offs = [(c * a - s * b, s * a + c * b) for a, b in offs]
    return np.array([[p[0] + a, p[1] + b, p[2]] for a, b in offs])


def check_goal(renderer: SceneRenderer, p: np.ndarray, shape: str, size, eye: np.ndarray,
               clearance_m: float, yaw_deg: float | None = None) -> str | None:
    """None if P_GT is usable from this camera, else the reason. yaw_deg: the object's long axis
    there (orientation tasks; None = as held, axis-aligned)."""
    sc = renderer.scene
    height = size[2] if shape == "box" else size[1]
    # 1. collision-free with clearance: object volume samples lifted 4 mm
    hx, hy = half_extents_xy(shape, size)
    xs = np.linspace(-hx - clearance_m, hx + clearance_m, 6)
    ys = np.linspace(-hy - clearance_m, hy + clearance_m, 6)
    zs = np.linspace(0.006, height, 4)
    if yaw_deg is not None:
        cy_, sy_ = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
        g = np.array([[p[0] + cy_ * a - sy_ * b, p[1] + sy_ * a + cy_ * b, p[2] + c] for a in xs for b in ys for c in zs],
                     np.float32)
    else:
        g = np.array([[p[0] + a, p[1] + b, p[2] + c] for a in xs for b in ys for c in zs], np.float32)
    dist = sc.compute_distance(o3d.core.Tensor(g)).numpy()
    if dist.min() < 0.004:
        return "collision"
    # 2. reachable from above: nothing over the footprint (+1 cm)
    top = footprint_probe(p + [0, 0, 0.005], shape, (hx * 2 + 0.02, hy * 2 + 0.02, height) if shape == "box" else (hx + 0.01, height), 1.0,
                          yaw_deg)
    up = np.tile([0.0, 0.0, 1.0], (len(top), 1))
    if np.isfinite(_cast(sc, top, up)).any():
        return "covered"
    # 3. visible: the surface at P_GT and around it is what the camera sees
    probes = footprint_probe(p + [0, 0, 0.002], shape, size, 0.6, yaw_deg)
    d = probes - eye
    dn = np.linalg.norm(d, axis=1)
    t = _cast(sc, np.tile(eye, (len(probes), 1)), d / dn[:, None])
    vis = t >= dn - 0.008
    if not vis[0] or vis.sum() < 4:
        return "occluded"
    return None


def sample_camera(rng: np.random.Generator, aim: np.ndarray, cfg: GenConfig) -> tuple[np.ndarray, dict]:
    r = float(rng.uniform(*cfg.distance_m))
    top = rng.random() < cfg.topdown_frac
    el = np.deg2rad(rng.uniform(*(cfg.topdown_elev_deg if top else cfg.oblique_elev_deg)))
    az = float(rng.uniform(0, 2 * np.pi))
    jitter = np.array([*rng.normal(0, 0.06, 2), 0.0])
    target = aim + jitter
    eye = target + r * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    T = look_at(eye, target)
    return T, {"distance_m": round(r, 3), "elevation_deg": round(float(np.rad2deg(el)), 1),
               "azimuth_deg": round(float(np.rad2deg(az)), 1), "view": "top_down" if top else "oblique"}


def _in_image(uv: np.ndarray, z: np.ndarray, cfg: GenConfig, border: int) -> bool:
    return bool(np.all(z > 0.1) and np.all(uv[:, 0] >= border) and np.all(uv[:, 0] <= cfg.width - 1 - border)
                and np.all(uv[:, 1] >= border) and np.all(uv[:, 1] <= cfg.height - 1 - border))


def _view_dirs(intr: CameraIntrinsics, T: np.ndarray) -> np.ndarray:
    uu, vv = np.meshgrid(np.arange(intr.width), np.arange(intr.height))
    d = np.stack([(uu - intr.cx) / intr.fx, (vv - intr.cy) / intr.fy, np.ones_like(uu, float)], -1)
    return d @ T[:3, :3].T


def noisy_frame(renderer: SceneRenderer, intr: CameraIntrinsics, T: np.ndarray, noise: StereoNoiseModel,
                rng: np.random.Generator, name: str):
    r = renderer.render(intr, T)
    spec_ids = [i for i, p in enumerate(renderer.parts) if p.tags.get("specular")]
    spec = np.isin(r.part_id, spec_ids) if spec_ids else None
    depth = noise.apply(r.depth_m, rng, focal_px=intr.fx, color=r.color, specular_mask=spec, normal_world=r.normal_world,
                        view_dir_world=_view_dirs(intr, T) if spec is not None else None, light_dir=renderer.light_dir)
    return RGBDFrame(r.color, depth, intr, T, name=name), r


def held_object_view(held, rng: np.random.Generator, cfg: GenConfig, intr: CameraIntrinsics) -> ObjectObservation:
    name, shape, size, rgb = held
    at = (20.0, 20.0)
    top_z = 0.3
    if shape == "box":
        ob = [box("object", (at[0] - size[0] / 2, at[1] - size[1] / 2, top_z), (at[0] + size[0] / 2, at[1] + size[1] / 2, top_z + size[2]), rgb, role="object")]
        h = size[2]
    else:
        ob = [textured_cylinder("object", at, top_z, size[0], size[1], rgb, role="object")]
        h = size[1]
    parts = pedestal_scene(ob, at, top_z)
    ren = SceneRenderer(parts)
    for _ in range(20):
        r = float(rng.uniform(0.4, 0.6))
        el = np.deg2rad(rng.uniform(35, 65))
        az = float(rng.uniform(0, 2 * np.pi))
        c = np.array([at[0], at[1], top_z + h / 2])
        T = look_at(c + r * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)]), c)
        frame, rr = noisy_frame(ren, intr, T, cfg.noise, rng, "object")
        mask = rr.part_id == len(parts) - 1
        if mask.sum() > 200 and np.count_nonzero(frame.depth_m[mask] > 0) > 100:
            return ObjectObservation(frame, mask)
    raise RuntimeError("could not render a usable object view")
