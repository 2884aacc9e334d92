"""Where the 3D view's camera looks from: framing a scene or a plan, and moving the tabs' cameras."""
from __future__ import annotations

import math

import numpy as np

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




def set_camera(server, eye, look_at) -> tuple[np.ndarray, np.ndarray]:
    """New tabs start here ("Reset view" too); open tabs are moved (the view follows the job)."""
    camera = (np.asarray(eye, float), np.asarray(look_at, float))
    ic = server.initial_camera
    ic.position, ic.look_at, ic.up = camera[0], camera[1], (0.0, 0.0, 1.0)
    for client in server.get_clients().values():
        with client.atomic():
            client.camera.up_direction = (0.0, 0.0, 1.0)
            client.camera.position = camera[0]
            client.camera.look_at = camera[1]
    return camera
