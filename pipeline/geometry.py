"""Cameras, RGB-D frames, rigid transforms.

Frames: `world` is z-up right-handed (ENU-like, metres); `cam` is OpenCV optical (x right, y down,
z forward). Transforms are 4x4 and named T_<to>_<from>: p_world = T_world_cam @ p_cam.
Point arrays are (N, 3).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import InputError

_SE3_TOL = 1e-4


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics in pixels for an image of width x height."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        for name in ("fx", "fy", "cx", "cy"):
            v = getattr(self, name)
            if not isinstance(v, (int, float, np.floating, np.integer)) or not np.isfinite(v):
                raise InputError(name, f"must be a finite number, got {v!r}")
        for name in ("width", "height"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v <= 0:
                raise InputError(name, f"must be a positive integer, got {v!r}")
        if self.fx <= 0 or self.fy <= 0:
            raise InputError("fx/fy", f"focal lengths must be positive, got fx={self.fx}, fy={self.fy}")
        # The principal point of a real camera lies inside the image; outside means the K
        # belongs to another resolution (the usual mistake after resizing).
        if not (0 <= self.cx <= self.width and 0 <= self.cy <= self.height):
            raise InputError(
                "cx/cy",
                f"principal point ({self.cx}, {self.cy}) lies outside the {self.width}x{self.height} "
                "image: these intrinsics belong to another resolution",
            )

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def scaled(self, width: int, height: int) -> "CameraIntrinsics":
        """The same camera at another resolution (per-axis scale)."""
        sx, sy = width / self.width, height / self.height
        return CameraIntrinsics(self.fx * sx, self.fy * sy, self.cx * sx, self.cy * sy, width, height)

    def to_dict(self) -> dict:
        return {"fx": float(self.fx), "fy": float(self.fy), "cx": float(self.cx), "cy": float(self.cy),
                "width": int(self.width), "height": int(self.height)}

    @classmethod
    def from_dict(cls, d: dict, field_name: str = "intrinsics") -> "CameraIntrinsics":
        if not isinstance(d, dict):
            raise InputError(field_name, f"must be an object with fx, fy, cx, cy, width, height; got {type(d).__name__}")
        missing = [k for k in ("fx", "fy", "cx", "cy", "width", "height") if k not in d]
        if missing:
            raise InputError(field_name, f"missing {', '.join(missing)}")
        try:
            return cls(float(d["fx"]), float(d["fy"]), float(d["cx"]), float(d["cy"]),
                       _as_int(d["width"], f"{field_name}.width"), _as_int(d["height"], f"{field_name}.height"))
        except InputError as e:
            raise InputError(f"{field_name}.{e.field}", e.problem) from None
        except (TypeError, ValueError) as e:
            raise InputError(field_name, f"values must be numbers ({e})") from None


def _as_int(v, name: str) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or float(v) != int(v):
        raise InputError(name, f"must be an integer, got {v!r}")
    return int(v)


def validate_pose(T, name: str = "T_world_cam") -> np.ndarray:
    """Return T as a float64 4x4 array, or raise InputError if it is not in SE(3)."""
    try:
        T = np.asarray(T, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(name, "must be a 4x4 numeric matrix") from None
    if T.shape != (4, 4):
        raise InputError(name, f"must be 4x4, got shape {T.shape}")
    if not np.all(np.isfinite(T)):
        raise InputError(name, "contains NaN or infinity")
    if not np.allclose(T[3], [0, 0, 0, 1], atol=_SE3_TOL):
        raise InputError(name, f"last row must be [0, 0, 0, 1], got {T[3].tolist()}")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-3) or np.linalg.det(R) < 0.999:
        raise InputError(name, "rotation part is not orthonormal with det +1 (not a rigid transform in SE(3))")
    return T


def invert_pose(T: np.ndarray) -> np.ndarray:
    """Inverse of an SE(3) transform: T_b_a from T_a_b."""
    R, t = T[:3, :3], T[:3, 3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ t
    return out


def transform_points(T_b_a: np.ndarray, p_a: np.ndarray) -> np.ndarray:
    """p_b = T_b_a @ p_a for (N, 3) points."""
    return p_a @ T_b_a[:3, :3].T + T_b_a[:3, 3]


def back_project(u: np.ndarray | float, v: np.ndarray | float, depth_m: np.ndarray | float,
                 intr: CameraIntrinsics) -> np.ndarray:
    """Pixel (u right, v down) + z-depth in metres -> point(s) in the camera frame, (N, 3)."""
    u, v, d = np.broadcast_arrays(np.asarray(u, float), np.asarray(v, float), np.asarray(depth_m, float))
    x = (u - intr.cx) * d / intr.fx
    y = (v - intr.cy) * d / intr.fy
    return np.stack([x, y, d], axis=-1).reshape(-1, 3)


def project(p_cam: np.ndarray, intr: CameraIntrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame points (N, 3) -> pixel coordinates (u, v) and z-depth (N,)."""
    p_cam = np.atleast_2d(p_cam)
    z = p_cam[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = intr.fx * p_cam[:, 0] / z + intr.cx
        v = intr.fy * p_cam[:, 1] / z + intr.cy
    return np.stack([u, v], axis=-1), z


def project_world(p_world: np.ndarray, intr: CameraIntrinsics, T_world_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World points -> pixels and depth in the camera given by T_world_cam."""
    return project(transform_points(invert_pose(T_world_cam), np.atleast_2d(p_world)), intr)


def depth_to_points_cam(depth_m: np.ndarray, intr: CameraIntrinsics, mask: np.ndarray | None = None,
                        stride: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Back-project every valid depth pixel (optionally masked, every `stride`-th row/column).

    Returns (p_cam (N, 3), pixel indices (N, 2) as (v, u))."""
    d = depth_m[::stride, ::stride]
    valid = np.isfinite(d) & (d > 0)
    if mask is not None:
        valid &= mask[::stride, ::stride]
    vv, uu = np.nonzero(valid)
    vv = vv * stride
    uu = uu * stride
    dd = depth_m[vv, uu].astype(np.float64)
    return back_project(uu, vv, dd, intr), np.stack([vv, uu], axis=-1)


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """T_world_cam for an OpenCV camera at `eye` looking at `target` (image 'up' towards +up)."""
    eye, target, up = (np.asarray(x, float) for x in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-6:  # looking straight along up: pick any horizontal x
        x = np.cross(z, [0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else np.cross(z, [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


@dataclass(frozen=True, eq=False)
class RGBDFrame:
    """A registered colour + depth image with its camera.

    color: uint8 HxWx3 RGB; depth_m: float32 HxW metres, 0 or NaN = no reading."""

    color: np.ndarray
    depth_m: np.ndarray
    intrinsics: CameraIntrinsics
    T_world_cam: np.ndarray = field(default_factory=lambda: np.eye(4))
    name: str = "frame"

    def __post_init__(self) -> None:
        n = self.name
        c = self.color
        if not isinstance(c, np.ndarray) or c.ndim != 3 or c.shape[2] != 3:
            raise InputError(f"{n}.color", f"must be an HxWx3 RGB array, got shape {getattr(c, 'shape', None)}")
        if c.dtype != np.uint8:
            raise InputError(f"{n}.color", f"must be uint8, got {c.dtype}")
        d = self.depth_m
        if not isinstance(d, np.ndarray) or d.ndim != 2:
            raise InputError(f"{n}.depth", f"must be an HxW array, got shape {getattr(d, 'shape', None)}")
        if d.shape != c.shape[:2]:
            raise InputError(f"{n}.depth", f"size {d.shape[1]}x{d.shape[0]} does not match color "
                                           f"{c.shape[1]}x{c.shape[0]}: depth must be registered to color")
        if d.dtype != np.float32:
            object.__setattr__(self, "depth_m", d.astype(np.float32))
        if (self.intrinsics.width, self.intrinsics.height) != (c.shape[1], c.shape[0]):
            raise InputError(f"{n}.intrinsics", f"are for {self.intrinsics.width}x{self.intrinsics.height} "
                                                f"but the image is {c.shape[1]}x{c.shape[0]}")
        object.__setattr__(self, "T_world_cam", validate_pose(self.T_world_cam, f"{n}.T_world_cam"))
        valid = np.isfinite(self.depth_m) & (self.depth_m > 0)
        if not valid.any():
            raise InputError(f"{n}.depth", "has no valid reading (all zero or NaN): check depth_scale and the file")
        if np.any(self.depth_m[valid] > 1e3):
            raise InputError(f"{n}.depth", "has readings over 1 km: depth_scale is probably wrong")

    @property
    def height(self) -> int:
        return self.color.shape[0]

    @property
    def width(self) -> int:
        return self.color.shape[1]
