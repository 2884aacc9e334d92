import numpy as np
import pytest

from pipeline.bench.noise import StereoNoiseModel
from pipeline.bench.render import SceneRenderer, box
from pipeline.bench.shapes import textured_cylinder
from pipeline.geometry import CameraIntrinsics, RGBDFrame, look_at


class Scene:
    """A rendered RGB-D view with the ground-truth mask of every part by name."""

    def __init__(self, frame: RGBDFrame, masks: dict[str, np.ndarray]):
        self.frame, self.masks = frame, masks


def render_scene(parts, eye, target, w=640, h=480, seed=0, noise=True) -> Scene:
    f = (w / 2) / np.tan(np.deg2rad(72) / 2)
    intr = CameraIntrinsics(f, f, (w - 1) / 2, (h - 1) / 2, w, h)
    T = look_at(eye, target)
    r = SceneRenderer(parts).render(intr, T)
    depth = StereoNoiseModel().apply(r.depth_m, np.random.default_rng(seed), focal_px=f, color=r.color) if noise else r.depth_m
    masks = {p.name: r.part_id == i for i, p in enumerate(parts)}
    return Scene(RGBDFrame(r.color, depth, intr, T, name="object"), masks)


def elevated_eye(target, dist, elev_deg, az_deg):
    el, az = np.deg2rad(elev_deg), np.deg2rad(az_deg)
    return np.asarray(target) + dist * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])


@pytest.fixture(scope="session")
def touching_scene() -> Scene:
    """A red box and a taller blue can touching on a wooden-coloured table, seen from 45 degrees."""
    z = 0.75
    parts = [box("floor", (-3, -3, -0.02), (3, 3, 0), (0.45, 0.45, 0.47)),
             box("table", (-0.6, -0.4, z - 0.04), (0.6, 0.4, z), (0.62, 0.5, 0.35)),
             box("red_box", (-0.09, -0.04, z), (0.0, 0.04, z + 0.05), (0.8, 0.12, 0.1)),
             textured_cylinder("blue_can", (0.035, 0.0), z, 0.035, 0.12, (0.15, 0.3, 0.8))]
    target = (-0.02, 0.0, z + 0.04)
    return render_scene(parts, elevated_eye(target, 0.6, 45, -60), target)
