"""Scene geometry from the scene depth: a world-z height map (2.5-D, max z per x-y cell).

Why a height map rather than a 3-D mesh in python-fcl: the placement manoeuvre is a *vertical*
descent, so what must be free is the whole column above the object's footprint, and the highest
observed surface in each column is exactly that test. A 3-D check at the final pose alone would
accept a spot under a shelf board that no top-down descent can reach. It is also ~10x cheaper to
build than an FCL BVH of the same depth mesh (see scripts/bench_pipeline.py); the tests
cross-check its verdicts against python-fcl on the triangulated depth mesh.

Unknown cells (never observed) are NaN: refinement treats them as unsupported, the planner as free
(the clearance margin covers small gaps).

Visibility (what the map alone gets wrong): the highest observed z per cell takes "not seen" for
"free" - the table top hidden behind a box reads as the floor seen through the gap under the table's
edge. So the model also keeps the camera and a conservative copy of its depth image, and answers
"was this point observed free?" by projection: a point is free when it projects into the image in
front of the first surface there (the ray to that pixel passed through it); behind the first
surface it is unseen, and so is anything where the camera has no reading. That is a single-view
occupancy test (exact for one depth image, no voxel grid to fill: a VoxelBlockGrid/TSDF marks only
a band around surfaces, and a ray-marched grid costs tens of ms per frame). Points outside the
image are outside the camera's view and are not counted as unseen (see docs/scene-model.md).
Refinement asks it for the columns above every footprint cell it considers (`unseen_top`).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from .errors import InputError
from .geometry import RGBDFrame, depth_to_points_cam, invert_pose, transform_points


@dataclass(frozen=True)
class SensorModel:
    """What a depth sensor's readings mean for the free-space test (docs/scene-model.md).

    noise: sigma(z) = sigma0_m + sigma_z2 * z^2 - structured light and stereo both measure a
    disparity, so a disparity error becomes a depth error growing with range squared.
    holes: besides surfaces that return nothing (a black board: unseen), a sensor leaves thin holes
    that are no surface - the projector's shadow beside a depth edge (structured light), occlusion
    borders and weak-texture speckle (stereo), dropouts between leaves or on far floors. An enclosed
    hole no wider than 2 * hole_thin_px (pooled px at 640 wide) takes the nearest reading on its rim
    (conservative: a point is free only in front of that); a wider one stays unseen - unless it is
    a baseline shadow: along an image row (the projector-camera or stereo baseline) a hole between
    a near reading z_n and a far one z_f is where the far surface is hidden from the projector (or
    the other camera) by the near edge, f * baseline_m * (1/z_n - 1/z_f) px wide; a run of holes no
    wider than that (x shadow_slack, + shadow_slack_px) takes the near reading, as a thin hole does."""
    name: str
    sigma0_m: float = 0.0
    sigma_z2: float = 0.0            # 1/m: sigma grows as sigma_z2 * z^2
    n_sigmas: float = 3.0            # a point is free this many sigmas in front of the reading
    flying_sigmas: float = 6.0       # a 3x3 depth range above this many sigmas is an edge (flying pixels)
    hole_thin_px: float = 0.0        # half-width of the widest sensor-artefact hole (0: every enclosed hole is unseen)
    baseline_m: float = 0.0          # projector-camera / stereo baseline along image rows (0: no shadow rule)
    shadow_slack: float = 1.25       # a shadow run may be this much wider than f B (1/z_n - 1/z_f) ...
    shadow_slack_px: float = 2.0     # ... plus this (edge pixels the flying-pixel filter dropped)
    # the part of a reading's error its neighbours share (a correlated disparity error, the sensor's
    # low-frequency distortion), as a multiple of the local scatter: no average over the marker's
    # readings removes it, so a surface height from them is this uncertain (refine's rest lift)
    common_frac: float = 0.0

    def sigma_m(self, z_m):
        return self.sigma0_m + self.sigma_z2 * np.square(z_m)


# Kinect v1 / PrimeSense / RealSense D4xx-like: 1/8-px disparity steps and ~0.1 px matching noise
# give ~1.5-2 mm at 1 m, ~1 cm at 2.3 m (the TUM desk frames' 1.5 cm depth steps there); ZED-like
# stereo (12 cm baseline, HD720): the generator's StereoNoiseModel, 0.85 mm at 1 m.
# common_frac: zed, the generator's stereo model (0.04 px correlated over 0.08 px white disparity
# noise); kinect, measured on the 8 real frames (13 px patches' median offset from the table plane
# over their scatter: 0.54-1.71, median 1.1; docs/scene-model.md part 4).
SENSORS = {
    "zed": SensorModel("zed", sigma0_m=0.0005, sigma_z2=0.00085, hole_thin_px=6.0, baseline_m=0.12, common_frac=0.5),
    "kinect": SensorModel("kinect", sigma0_m=0.0005, sigma_z2=0.002, hole_thin_px=6.0, baseline_m=0.075,
                          common_frac=1.0),
}
DEFAULT_SENSOR = "zed"   # the synthetic benchmark's camera; a scene names its own (task.json scene.sensor)


def sensor_model(name: str | None) -> SensorModel:
    if name is None:
        name = DEFAULT_SENSOR
    if name not in SENSORS:
        raise InputError("scene.sensor", f"unknown sensor {name!r}; known: {', '.join(sorted(SENSORS))}")
    return SENSORS[name]


@dataclass(frozen=True)
class SceneModelConfig:
    cell_m: float = 0.01
    max_points: int = 100_000      # pick the depth stride to stay under this (~7 mm spacing at 2 m)
    max_range_m: float = 8.0
    edge_jump_m: float = 0.03      # drop pixels whose 3x3 depth range exceeds this + edge_jump_rel*d:
    edge_jump_rel: float = 0.03    # flying pixels at depth edges would fill the space between surfaces
    min_count: int = 1
    max_cells: int = 4_000_000     # ~20 m x 20 m at 1 cm
    visibility: bool = True        # keep the camera + depth for the free-space test (unseen_top)
    free_pool_px: int = 640        # the free-space test's depth copy is at most this wide (min-pooled)
    free_margin_m: float = 0.005   # a point is free when it lies this much (+ free_margin_rel * depth)
    free_margin_rel: float = 0.005 # in front of the nearest surface in its (pooled) pixel (pooling, 1 cm cells),
    sensor: str = DEFAULT_SENSOR   # ...or the sensor's n_sigmas * sigma(depth) where that is larger


@dataclass(eq=False)
class HeightMap:
    """height[iy, ix] = highest observed z (world) in cell [x0 + ix*cell, x0 + (ix+1)*cell) x ..."""

    x0: float
    y0: float
    cell_m: float
    height: np.ndarray     # float32 (ny, nx), NaN = unknown
    count: np.ndarray      # int32 (ny, nx)
    _dilated: dict = field(default_factory=dict, repr=False)
    # visibility (None when built without a camera: every unobserved point then counts as free)
    T_cam_world: np.ndarray | None = None   # 4x4
    K_free: np.ndarray | None = None        # 3x3 intrinsics of free_depth_m's resolution
    free_depth_m: np.ndarray | None = None  # float32, nearest depth in each pooled pixel; NaN = no reading (unseen), inf = beyond range
    free_margin_m: float = 0.005
    free_margin_rel: float = 0.005
    sensor: SensorModel = field(default_factory=lambda: SENSORS[DEFAULT_SENSOR])
    _unknown: np.ndarray | None = field(default=None, repr=False)

    @property
    def has_visibility(self) -> bool:
        return self.free_depth_m is not None

    def _margin(self, d: np.ndarray) -> np.ndarray:
        """How far in front of a reading d a point must be to count as seen free."""
        df = np.where(np.isfinite(d), d, 0).astype(np.float32)
        lin = np.float32(self.free_margin_m) + np.float32(self.free_margin_rel) * df
        sm = self.sensor
        return np.maximum(lin, np.float32(sm.n_sigmas) * (np.float32(sm.sigma0_m) + np.float32(sm.sigma_z2) * df * df))

    def surface_band_m(self, p_world: np.ndarray) -> float:
        """How far above a surface point the free-space test cannot see: a point must be the free
        margin in front of the reading to count as free, and the (min-pooled) reading itself lies up
        to ~2 sigma in front of the true surface; 0 without visibility or behind the camera."""
        z = self.camera_depth_m(p_world)
        if not self.has_visibility or z is None:
            return 0.0
        return float(self._margin(np.array([z], np.float32))[0] + 2.0 * self.sensor.sigma_m(z))

    def camera_depth_m(self, p_world: np.ndarray) -> float | None:
        """The scene camera's depth (z) of a world point; None without a camera pose or behind it."""
        if self.T_cam_world is None:
            return None
        z = float((self.T_cam_world[:3, :3] @ np.asarray(p_world, float) + self.T_cam_world[:3, 3])[2])
        return z if z > 0 else None

    def observed_free(self, p_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(free, in_view) per world point (N, 3): in_view = projects into the image; free = in view
        and in front of the first surface there (the camera's ray passed through it)."""
        p = np.asarray(p_world, np.float64).reshape(-1, 3)
        if not self.has_visibility:
            n = len(p)
            return np.ones(n, bool), np.zeros(n, bool)
        R, t = self.T_cam_world[:3, :3], self.T_cam_world[:3, 3]
        pc = p @ R.T + t
        z = pc[:, 2]
        K = self.K_free
        H, W = self.free_depth_m.shape
        zs = np.where(z > 1e-6, z, 1.0)
        u = np.floor(K[0, 0] * pc[:, 0] / zs + K[0, 2] + 0.5).astype(np.int64)
        v = np.floor(K[1, 1] * pc[:, 1] / zs + K[1, 2] + 0.5).astype(np.int64)
        in_view = (z > 1e-6) & (u >= 0) & (u < W) & (v >= 0) & (v < H)
        d = np.full(len(p), -np.inf)
        d[in_view] = self.free_depth_m[v[in_view], u[in_view]]
        # NaN: no reading inside the scene (a dark or specular surface): nothing along that ray is
        # seen free. inf: no reading in a region open to the image border (beyond range, sky)
        with np.errstate(invalid="ignore"):
            free = in_view & (z < d - self._margin(d))
        return free, in_view

    def unseen_top(self, ix: np.ndarray, iy: np.ndarray, z_lo: np.ndarray, z_hi: float,
                   step_m: float = 0.02, z_fine: float | None = None, coarse_m: float = 0.05,
                   fine_band_m: float | None = None) -> np.ndarray:
        return self.unseen_top_banded(ix, iy, z_lo, z_hi, step_m, z_fine, coarse_m, fine_band_m)[0]

    def unseen_top_banded(self, ix: np.ndarray, iy: np.ndarray, z_lo: np.ndarray, z_hi: float,
                          step_m: float = 0.02, z_fine: float | None = None, coarse_m: float = 0.05,
                          fine_band_m: float | None = None, band_lo_m: float | None = None,
                          band_cells: np.ndarray | None = None,
                          occluder_clear_m: float = 0.02, levels_from_m: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Highest z in [z_lo, z_hi] of the column over each cell (ix, iy) that the camera did not
        see free, NaN where the whole range was seen free (or lies outside the view). A point behind
        the first surface along its ray, or where the camera has no reading, is unseen. Sampled every
        step_m up to z_fine (default z_hi; from z_fine - 2 fine_band_m when that is given) and every
        coarse_m elsewhere: what must be resolved finely is near the marker's surface; far above or
        below it an unseen region is a volume (the shadow of something tall, a hidden table top).

        Occluded band (band_lo_m given): in a cell of band_cells whose column is seen free from z_lo
        up to band_lo_m, unseen samples at or above band_lo_m that lie behind a *reading* more than
        occluder_clear_m sideways of the cell (something standing in front, between the camera and
        the column, not over it: its readings would be in the height map there) are reported in the
        second array (their top) instead of the first. Anything in that band would have to hang over
        the cell or overhang from its side, since the space under it was seen free. Holes (no reading)
        and samples below band_lo_m always count as unseen.

        levels_from_m: the lowest level (default: the lowest z_lo), so that a subset of the cells
        is sampled at the very levels the whole set would be."""
        ix, iy = np.asarray(ix).ravel(), np.asarray(iy).ravel()
        z_lo = np.broadcast_to(np.asarray(z_lo, np.float64), ix.shape).ravel()
        out = np.full(ix.shape, np.nan)
        band_top = np.full(ix.shape, np.nan)
        if not self.has_visibility or len(ix) == 0 or not np.isfinite(z_lo).any():
            return out, band_top
        zmin = float(np.nanmin(z_lo)) if levels_from_m is None else float(levels_from_m)
        z_fine = z_hi if z_fine is None else min(z_fine, z_hi)
        # fine within fine_below_m under z_fine's band too (the marker's surface), coarse further down
        lo_fine = max(zmin, z_fine - 2 * fine_band_m) if fine_band_m else zmin
        below = np.arange(lo_fine - coarse_m, zmin - 1e-9, -coarse_m)[::-1] if lo_fine > zmin else np.zeros(0)
        fine = np.arange(lo_fine, z_fine, step_m) if z_fine > lo_fine else np.zeros(0)
        start = fine[-1] + step_m if len(fine) else lo_fine
        levels = np.concatenate([below, fine, np.arange(start, z_hi, coarse_m), [z_hi]]).astype(np.float32)
        # camera coordinates of each cell's column: p_cam(z) = b + z * r3 (dense cells x levels,
        # float32: ~10x quicker than gathering the points first)
        R, t = self.T_cam_world[:3, :3].astype(np.float32), self.T_cam_world[:3, 3].astype(np.float32)
        x, y = (v.astype(np.float32) for v in self.cell_center(ix, iy))
        bx = R[0, 0] * x + R[0, 1] * y + t[0]
        by = R[1, 0] * x + R[1, 1] * y + t[1]
        bz = R[2, 0] * x + R[2, 1] * y + t[2]
        zc = bz[:, None] + levels[None, :] * R[2, 2]
        xc = bx[:, None] + levels[None, :] * R[0, 2]
        yc = by[:, None] + levels[None, :] * R[1, 2]
        K = self.K_free
        H, W = self.free_depth_m.shape
        pos = zc > 1e-6
        inv = np.where(pos, 1.0 / np.where(pos, zc, 1.0), 0.0).astype(np.float32)
        u = np.floor(xc * inv * np.float32(K[0, 0]) + np.float32(K[0, 2] + 0.5)).astype(np.int32)
        v = np.floor(yc * inv * np.float32(K[1, 1]) + np.float32(K[1, 2] + 0.5)).astype(np.int32)
        in_view = pos & (u >= 0) & (u < W) & (v >= 0) & (v < H)
        vc, uc = np.clip(v, 0, H - 1), np.clip(u, 0, W - 1)
        d = self.free_depth_m[vc, uc]
        with np.errstate(invalid="ignore"):
            free = zc < d - self._margin(d)                               # NaN d -> False (unseen)
        unseen = in_view & ~free & (levels[None, :] >= z_lo[:, None])
        if band_lo_m is not None and unseen.any():
            cells = np.ones(ix.shape, bool) if band_cells is None else np.asarray(band_cells, bool).ravel()
            # candidates: band cells whose unseen samples all lie at or above band_lo_m
            ok = cells & unseen.any(axis=1) & ~(unseen & (levels[None, :] < band_lo_m)).any(axis=1)
            if ok.any():
                # the reading in front of a sample lies (1 - d/zc) of the way from it to the camera
                C = invert_pose(self.T_cam_world)[:3, 3]
                ci, li = np.nonzero(unseen & ok[:, None])
                dd, zz = d[ci, li].astype(np.float64), zc[ci, li].astype(np.float64)
                with np.errstate(invalid="ignore", divide="ignore"):
                    side_m = (1.0 - dd / zz) * np.hypot(x[ci] - C[0], y[ci] - C[1])
                not_band = ~(np.isfinite(dd) & (side_m > occluder_clear_m))
                ok[ci[not_band]] = False
            if ok.any():
                band_top[ok] = np.where(unseen[ok], levels[None, :], -np.inf).max(axis=1)
                unseen[ok] = False
        any_u = unseen.any(axis=1)
        if any_u.any():
            top = np.where(unseen[any_u], levels[None, :], -np.inf).max(axis=1)
            out[any_u] = top
        return out, band_top

    @property
    def unknown(self) -> np.ndarray:
        """bool (ny, nx): cells with no observed surface, or whose column above the observed surface
        (from 3 cm up to 5 cm above the highest surface within 15 cm) the camera did not see free -
        the shadows behind objects, a floor seen under a table whose top was hidden. For display;
        refinement asks unseen_top for exactly the columns and heights it needs."""
        if self._unknown is None:
            unk = np.isnan(self.height)
            if self.has_visibility:
                iy, ix = np.nonzero(~unk)
                hz = self.height[iy, ix].astype(np.float64)
                x, y = self.cell_center(ix, iy)
                top = np.maximum(hz + 0.10, np.nan_to_num(self.max_within(0.15, x, y), nan=-1e6) + 0.05)
                f = np.linspace(0.0, 1.0, 6)
                zs = (hz + 0.03)[None, :] + f[:, None] * (top - hz - 0.03)[None, :]
                pts = np.stack([np.broadcast_to(x, zs.shape), np.broadcast_to(y, zs.shape), zs], -1).reshape(-1, 3)
                free, in_view = self.observed_free(pts)
                bad = (in_view & ~free).reshape(len(f), -1).any(axis=0)
                unk[iy[bad], ix[bad]] = True
            self._unknown = unk
        return self._unknown

    @property
    def shape(self) -> tuple[int, int]:
        return self.height.shape

    def cell_of(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        ix = np.floor((np.asarray(x) - self.x0) / self.cell_m).astype(np.int64)
        iy = np.floor((np.asarray(y) - self.y0) / self.cell_m).astype(np.int64)
        return ix, iy

    def cell_center(self, ix, iy) -> tuple[np.ndarray, np.ndarray]:
        return self.x0 + (np.asarray(ix) + 0.5) * self.cell_m, self.y0 + (np.asarray(iy) + 0.5) * self.cell_m

    def inside(self, ix, iy) -> np.ndarray:
        ny, nx = self.shape
        return (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)

    def height_at(self, x: float, y: float, radius_m: float = 0.0) -> float:
        """Highest observed z within radius_m of (x, y); NaN if nothing was observed there."""
        if radius_m <= 0:
            ix, iy = self.cell_of(x, y)
            return float(self.height[iy, ix]) if self.inside(ix, iy) else float("nan")
        return float(self.max_within(radius_m, np.array([x]), np.array([y]))[0])

    def max_in_disk(self, radius_m: float, x: float, y: float) -> float:
        """Highest z over the cells any part of which lies within radius_m of (x, y), at full
        resolution (NaN if none observed): the exact answer for one point, where max_within's pooled
        copy reaches up to ~1.5 pooled cells farther (12 cm at 25 cm, 1 cm cells)."""
        ny, nx = self.shape
        c = self.cell_m
        i0, i1 = max(0, int(np.floor((x - radius_m - self.x0) / c))), min(nx, int(np.floor((x + radius_m - self.x0) / c)) + 1)
        j0, j1 = max(0, int(np.floor((y - radius_m - self.y0) / c))), min(ny, int(np.floor((y + radius_m - self.y0) / c)) + 1)
        if i0 >= i1 or j0 >= j1:
            return float("nan")
        # distance from (x, y) to each cell's square (0 inside it)
        gx = np.maximum(0.0, np.abs(self.x0 + (np.arange(i0, i1) + 0.5) * c - x) - c / 2)
        gy = np.maximum(0.0, np.abs(self.y0 + (np.arange(j0, j1) + 0.5) * c - y) - c / 2)
        near = np.hypot(gx[None, :], gy[:, None]) <= radius_m
        h = self.height[j0:j1, i0:i1][near]
        h = h[~np.isnan(h)]
        return float(h.max()) if h.size else float("nan")

    def max_within(self, radius_m: float, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Highest z within radius_m of each (x, y) (NaN where nothing observed). Cached per radius.

        Large radii work on a max-pooled copy (cells up to ~radius/6), dilated by one pooled cell
        more than needed: conservative, and far cheaper than a wide kernel at full resolution."""
        key = round(radius_m / self.cell_m)
        if key not in self._dilated:
            pool = max(1, key // 6)
            filled = np.where(np.isnan(self.height), -1e6, self.height).astype(np.float32)
            if pool > 1:
                ny, nx = filled.shape
                py, px = -ny % pool, -nx % pool
                filled = np.pad(filled, ((0, py), (0, px)), constant_values=-1e6)
                filled = filled.reshape(filled.shape[0] // pool, pool, filled.shape[1] // pool, pool).max(axis=(1, 3))
            r = int(np.ceil(key / pool)) + (1 if pool > 1 else 0)
            if r > 0:
                k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
                filled = cv2.dilate(filled, k, borderType=cv2.BORDER_CONSTANT, borderValue=-1e6)
            self._dilated[key] = (pool, filled)
        pool, d = self._dilated[key]
        ix, iy = self.cell_of(x, y)
        ins = self.inside(ix, iy)
        out = np.full(np.shape(x), np.nan)
        v = d[iy[ins] // pool, ix[ins] // pool]
        out[ins] = np.where(v < -1e5, np.nan, v)
        return out

    @property
    def bounds_xy(self) -> tuple[float, float, float, float]:
        ny, nx = self.shape
        return self.x0, self.y0, self.x0 + nx * self.cell_m, self.y0 + ny * self.cell_m


def filter_flying_pixels(depth_m: np.ndarray, jump_m: float, jump_rel: float,
                         sensor: SensorModel | None = None) -> np.ndarray:
    """Valid-depth mask without pixels on depth discontinuities (and next to holes). With a sensor,
    the threshold is at least its flying_sigmas * sigma(depth): far noisy readings are no edge."""
    d = np.nan_to_num(depth_m, nan=0.0).astype(np.float32)
    valid = d > 0
    big = np.where(valid, d, np.float32(1e4))
    k = np.ones((3, 3), np.uint8)
    dmax = cv2.dilate(d, k)
    dmin = cv2.erode(big, k)
    thr = jump_m + jump_rel * d
    if sensor is not None:
        thr = np.maximum(thr, sensor.flying_sigmas * sensor.sigma_m(d))
    return valid & ((dmax - dmin) <= thr)


def build_scene_model(frame: RGBDFrame, cfg: SceneModelConfig = SceneModelConfig()) -> HeightMap:
    h, w = frame.depth_m.shape
    sensor = sensor_model(cfg.sensor)
    stride = max(1, int(np.ceil(np.sqrt(h * w / cfg.max_points))))
    keep = filter_flying_pixels(frame.depth_m, cfg.edge_jump_m, cfg.edge_jump_rel, sensor)
    keep &= frame.depth_m <= cfg.max_range_m
    p_cam, _ = depth_to_points_cam(frame.depth_m, frame.intrinsics, keep, stride=stride)
    if len(p_cam) < 10:
        raise InputError("scene.depth", "has fewer than 10 usable readings after removing edges and far points")
    p = transform_points(frame.T_world_cam, p_cam)
    c = cfg.cell_m
    lo = np.floor(p[:, :2].min(axis=0) / c) * c
    hi = p[:, :2].max(axis=0)
    n = np.ceil((hi - lo) / c).astype(int) + 1
    if n[0] * n[1] > cfg.max_cells:  # keep the part of the scene near the camera's footprint centre
        centre = np.median(p[:, :2], axis=0)
        half = np.sqrt(cfg.max_cells) * c / 2
        sel = np.all(np.abs(p[:, :2] - centre) < half, axis=1)
        p = p[sel]
        lo = np.floor(p[:, :2].min(axis=0) / c) * c
        n = np.ceil((p[:, :2].max(axis=0) - lo) / c).astype(int) + 1
    ix = ((p[:, 0] - lo[0]) / c).astype(np.int64)
    iy = ((p[:, 1] - lo[1]) / c).astype(np.int64)
    flat = iy * n[0] + ix
    height = np.full(n[0] * n[1], -np.inf, np.float32)
    np.maximum.at(height, flat, p[:, 2].astype(np.float32))
    count = np.bincount(flat, minlength=n[0] * n[1]).astype(np.int32)
    height[count < cfg.min_count] = np.nan
    height[~np.isfinite(height)] = np.nan
    hm = HeightMap(x0=float(lo[0]), y0=float(lo[1]), cell_m=c, height=height.reshape(n[1], n[0]),
                   count=count.reshape(n[1], n[0]))
    if cfg.visibility:
        hm.T_cam_world = invert_pose(frame.T_world_cam)
        hm.K_free, hm.free_depth_m = free_space_depth(frame.depth_m, keep, frame.intrinsics, cfg.free_pool_px,
                                                      sensor.hole_thin_px, sensor)
        hm.free_margin_m, hm.free_margin_rel, hm.sensor = cfg.free_margin_m, cfg.free_margin_rel, sensor
    return hm


def free_space_depth(depth_m: np.ndarray, valid: np.ndarray, intr, max_px: int,
                     thin_px: float = 0.0, sensor: SensorModel | None = None) -> tuple[np.ndarray, np.ndarray]:
    """A conservative small copy of the depth image for the free-space test: each pixel holds the
    nearest valid reading of its k x k block (so a point beside a silhouette counts as behind the
    nearer surface, and sparse holes do not open the view); blocks without a reading are NaN
    (unseen) or inf (beyond range), see below."""
    h, w = depth_m.shape
    k = max(1, int(np.ceil(w / max_px)))
    d = np.where(valid, depth_m, np.float32(np.inf)).astype(np.float32, copy=False)
    ph, pw = -h % k, -w % k
    if ph or pw:
        d = np.pad(d, ((0, ph), (0, pw)), constant_values=np.inf)
    if k > 1:  # block minimum: erode with a k x k box anchored at its corner, keep every k-th pixel
        d = np.ascontiguousarray(cv2.erode(d, np.ones((k, k), np.uint8), anchor=(0, 0),
                                           borderType=cv2.BORDER_CONSTANT, borderValue=float("inf"))[::k, ::k])
    # Where there is no reading: enclosed by readings, it is a surface that returned none (a black
    # board, a screen) - unseen (NaN); open to the image border, the rays went beyond range - free
    holes = ~np.isfinite(d)
    if holes.any():
        # thin gaps (depth-edge pixels the flying-pixel filter dropped, stereo occlusion borders)
        # take the nearest reading beside them
        near = cv2.erode(d, np.ones((5, 5), np.uint8), borderType=cv2.BORDER_REPLICATE)
        d = np.where(holes, near, d)
        holes = ~np.isfinite(d)
    if holes.any():
        n, lab = cv2.connectedComponents(holes.astype(np.uint8), connectivity=4)
        edge = np.unique(np.concatenate([lab[0], lab[-1], lab[:, 0], lab[:, -1]]))
        enclosed = holes & ~np.isin(lab, edge[edge > 0])
        if thin_px > 0 and enclosed.any():
            _fill_thin_holes(d, enclosed, lab, n, thin_px * d.shape[1] / 640.0)
        if sensor is not None and sensor.baseline_m > 0 and enclosed.any():
            _fill_baseline_shadows(d, enclosed & ~np.isfinite(d), intr.fx / k, sensor)
        d[enclosed & ~np.isfinite(d)] = np.nan
    K = np.array([[intr.fx / k, 0, (intr.cx + 0.5) / k - 0.5], [0, intr.fy / k, (intr.cy + 0.5) / k - 0.5], [0, 0, 1.0]])
    return K, d



def _fill_baseline_shadows(d: np.ndarray, hole: np.ndarray, fx_px: float, sensor: SensorModel) -> None:
    """In place: each run of `hole` along a row, between two readings, no wider than the shadow the
    nearer one casts on the farther one along the baseline (SensorModel), takes the nearer reading.
    A black board beside nothing nearer keeps its hole: with rims at one depth the shadow is 0 px."""
    rows, cols = np.nonzero(hole)
    if not len(rows):
        return
    w = d.shape[1]
    # runs: consecutive hole pixels in one row
    brk = np.flatnonzero((np.diff(rows) != 0) | (np.diff(cols) != 1)) + 1
    starts, ends = np.r_[0, brk], np.r_[brk, len(rows)] - 1
    r, a, b = rows[starts], cols[starts], cols[ends]
    inner = (a > 0) & (b < w - 1)
    r, a, b = r[inner], a[inner], b[inner]
    z_l, z_r = d[r, a - 1], d[r, b + 1]
    ok = np.isfinite(z_l) & np.isfinite(z_r) & (z_l > 0) & (z_r > 0)
    r, a, b, z_l, z_r = r[ok], a[ok], b[ok], z_l[ok], z_r[ok]
    shadow_px = fx_px * sensor.baseline_m * np.abs(1.0 / z_l - 1.0 / z_r)
    fill = (b - a + 1) <= shadow_px * sensor.shadow_slack + sensor.shadow_slack_px
    for ri, ai, bi, z in zip(r[fill], a[fill], b[fill], np.minimum(z_l, z_r)[fill]):
        d[ri, ai:bi + 1] = z


def _fill_thin_holes(d: np.ndarray, enclosed: np.ndarray, lab: np.ndarray, n: int, thin_px: float) -> None:
    """In place: enclosed holes whose widest point is at most 2 * thin_px take the nearest reading
    on their rim (sensor artefacts, not surfaces; see SensorModel)."""
    dist = cv2.distanceTransform(enclosed.astype(np.uint8), cv2.DIST_L2, 3)
    width = np.zeros(n, np.float32)
    np.maximum.at(width, lab[enclosed], dist[enclosed])
    thin = width <= thin_px
    thin[0] = False
    if not thin.any():
        return
    # the rim: readings within 2 px of each hole (labels spread by a max filter; a reading between
    # two holes counts for the larger label, which is conservative enough for a minimum)
    grown = cv2.dilate(np.where(enclosed, lab, 0).astype(np.float32), np.ones((5, 5), np.uint8)).astype(np.int64)
    rim = np.isfinite(d) & (grown > 0)
    near = np.full(n, np.inf, np.float32)
    np.minimum.at(near, grown[rim], d[rim])
    fill = enclosed & thin[lab]
    d[fill] = near[lab[fill]]
