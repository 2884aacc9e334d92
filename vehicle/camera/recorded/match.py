"""Colour, depth and pose of a recording matched by timestamp, and depth registered to colour. Pure.

The colour frame is the anchor: the one nearest `at_s` seconds after the first colour frame; the
depth image is the nearest to it (refused past the skew bound), the pose is interpolated at its
time (pipeline/pose_stream: position linear, attitude slerp) and must be bracketed by the stream."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from pipeline.geometry import CameraIntrinsics
from pipeline.pose_stream import PoseLookupError, PoseSample, body_pose_at

from .errors import RecordingError

DEFAULT_MAX_SKEW_S = 0.02        # TUM's associate.py bound: one 30 Hz frame apart is too far


@dataclass(frozen=True)
class Match:
    colour_index: int
    depth_index: int
    t_s: float                   # the colour frame's stamp: the frame's time
    skew_s: float                # depth stamp - colour stamp


def nearest(times_s: np.ndarray, t_s: float) -> int:
    i = int(np.searchsorted(times_s, t_s))
    if i == 0:
        return 0
    if i >= len(times_s):
        return len(times_s) - 1
    return i if times_s[i] - t_s < t_s - times_s[i - 1] else i - 1


def match_frame(colour_times_s: Sequence[float], depth_times_s: Sequence[float], at_s: float,
                max_skew_s: float = DEFAULT_MAX_SKEW_S, depth_topic: str = "depth",
                t_first_s: float | None = None, t_last_s: float | None = None) -> Match:
    """The colour frame nearest `at_s` after the first colour frame (t_first_s; default the first
    listed) and the depth image nearest it. Both time lists ascending (they may be a window of the
    recording around the frame: t_first_s / t_last_s then give the whole recording's span)."""
    ct, dt = np.asarray(colour_times_s, float), np.asarray(depth_times_s, float)
    if ct.size == 0:
        raise RecordingError("no_colour", "the recording holds no colour image")
    if dt.size == 0:
        raise RecordingError("no_depth", f"{depth_topic} holds no depth image")
    first = ct[0] if t_first_s is None else t_first_s
    last = ct[-1] if t_last_s is None else t_last_s
    if at_s < -0.05 or at_s > last - first + 0.05:   # 50 ms: stamps rounded by a writer still land
        raise RecordingError("no_colour", f"--at {at_s:g} s is outside the recording's colour frames "
                                          f"(0 to {last - first:.3f} s after the first)")
    i = nearest(ct, first + at_s)
    j = nearest(dt, ct[i])
    skew = float(dt[j] - ct[i])
    if abs(skew) > max_skew_s:
        raise RecordingError("skew", f"the depth image nearest the colour frame at t={ct[i]:.3f} s is "
                                     f"{skew * 1000:+.1f} ms away on {depth_topic} (bound {max_skew_s * 1000:.0f} ms): "
                                     "the streams are not synchronised there; take another --at or raise --max-skew-ms")
    return Match(i, j, float(ct[i]), skew)


def pose_at(poses: Sequence[PoseSample], t_s: float, pose_topic: str = "pose") -> np.ndarray:
    """The recorded pose at t_s, interpolated between the two samples around it; a frame outside
    the pose stream is refused (a recording has no 'newer pose' to wait for)."""
    if not poses:
        raise RecordingError("no_pose", f"{pose_topic} holds no pose")
    if t_s > poses[-1].t_s + 1e-9:
        raise RecordingError("pose_ends", f"{pose_topic} ends at t={poses[-1].t_s:.3f} s, "
                                          f"{(t_s - poses[-1].t_s) * 1000:.0f} ms before the frame at t={t_s:.3f} s: "
                                          "no pose brackets the frame; take an earlier --at")
    if t_s < poses[0].t_s - 1e-9:
        raise RecordingError("pose_ends", f"{pose_topic} starts at t={poses[0].t_s:.3f} s, after the frame at "
                                          f"t={t_s:.3f} s: no pose brackets the frame; take a later --at")
    try:
        return body_pose_at(poses, t_s, 0.0).T_world_body
    except PoseLookupError as e:
        raise RecordingError("no_pose", f"{pose_topic}: {e}") from None


def sort_poses(poses: list[PoseSample]) -> list[PoseSample]:
    """Time order, duplicates (same stamp) dropped."""
    out: list[PoseSample] = []
    for s in sorted(poses, key=lambda s: s.t_s):
        if not out or s.t_s > out[-1].t_s:
            out.append(s)
    return out


def register_depth(depth_m: np.ndarray, K_depth: CameraIntrinsics, K_colour: CameraIntrinsics,
                   T_colour_depth: np.ndarray) -> np.ndarray:
    """A depth image of the depth camera as depth along the colour camera's z, on the colour camera's
    pixel grid: each reading back-projected, moved by T_colour_depth, projected; the nearest wins
    where two land on one pixel; pixels no reading lands on are 0 (missing)."""
    h, w = depth_m.shape
    v, u = np.nonzero(np.isfinite(depth_m) & (depth_m > 0))
    z = depth_m[v, u].astype(np.float64)
    p = np.stack([(u - K_depth.cx) * z / K_depth.fx, (v - K_depth.cy) * z / K_depth.fy, z], axis=1)
    T = np.asarray(T_colour_depth, float)
    q = p @ T[:3, :3].T + T[:3, 3]
    zc = q[:, 2]
    ok = zc > 1e-6
    uc = np.round(K_colour.fx * q[ok, 0] / zc[ok] + K_colour.cx).astype(np.int64)
    vc = np.round(K_colour.fy * q[ok, 1] / zc[ok] + K_colour.cy).astype(np.int64)
    zc = zc[ok]
    inside = (uc >= 0) & (uc < K_colour.width) & (vc >= 0) & (vc < K_colour.height)
    uc, vc, zc = uc[inside], vc[inside], zc[inside]
    out = np.full(K_colour.height * K_colour.width, np.inf)
    np.minimum.at(out, vc * K_colour.width + uc, zc)
    out[~np.isfinite(out)] = 0.0
    return out.reshape(K_colour.height, K_colour.width).astype(np.float32)


def needs_registration(K_depth: CameraIntrinsics | None, K_colour: CameraIntrinsics,
                       T_colour_depth: np.ndarray | None, depth_shape: tuple[int, int]) -> bool:
    """Whether the recording says depth and colour are different cameras (else depth is taken as
    registered: an aligned_depth_to_color topic)."""
    if K_depth is None:
        return False
    same_k = np.allclose(K_depth.K, K_colour.K, atol=1e-6) and (K_depth.width, K_depth.height) == \
        (K_colour.width, K_colour.height)
    same_pose = T_colour_depth is None or np.allclose(T_colour_depth, np.eye(4), atol=1e-9)
    return not (same_k and same_pose and depth_shape == (K_colour.height, K_colour.width))
