"""Position quality -> settle / release gates, and the refusal when the estimate cannot support the
placement. Pure; no I/O.

A gate compares the *estimate* with the plan. The object lands where the vehicle truly is, which
differs from the estimate by its error; so with a 1-sigma error `s` the release is only within the
placement tolerance when   release_gate + k*s <= placement_tolerance   and a gate tighter than k*s
waits on noise, never on the vehicle. Both are derived here from the vehicle's own covariance.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from .safety import VehicleError
from .status import VehicleStatus


@dataclass(frozen=True)
class PositionQuality:
    sigma_xy_m: float        # 1-sigma of the horizontal position estimate (worst axis)
    sigma_z_m: float
    source: str              # which message gave it (ODOMETRY covariance, ESTIMATOR_STATUS accuracy)

    @property
    def sigma_m(self) -> float:
        return max(self.sigma_xy_m, self.sigma_z_m)


@dataclass(frozen=True)
class Gates:
    approach_tolerance_m: float
    approach_max_speed_m_s: float
    release_tolerance_m: float
    release_max_speed_m_s: float
    placement_tolerance_m: float
    sigma_xy_m: float | None
    sigma_z_m: float | None
    k_sigma: float
    worst_release_error_m: float | None   # release gate + k sigma: what the release can be off by
    quality_source: str

    def to_dict(self) -> dict:
        return {k: (round(v, 4) if isinstance(v, float) else v) for k, v in asdict(self).items()}


def derive_gates(q: PositionQuality | None, *, approach_tolerance_m: float, approach_max_speed_m_s: float,
                 release_tolerance_m: float, release_max_speed_m_s: float, placement_tolerance_m: float,
                 k_sigma: float) -> Gates:
    """Configured gates, widened to k sigma of the estimate where they are tighter than its noise.
    Speeds widen too: the estimated velocity of a still vehicle is noisy by about sigma / 0.1 s."""
    if q is None:
        return Gates(approach_tolerance_m, approach_max_speed_m_s, release_tolerance_m, release_max_speed_m_s,
                     placement_tolerance_m, None, None, k_sigma, None, "none")
    ks = k_sigma * q.sigma_m
    rel = max(release_tolerance_m, ks)
    return Gates(approach_tolerance_m=max(approach_tolerance_m, 2 * ks),
                 approach_max_speed_m_s=max(approach_max_speed_m_s, ks / 0.1),
                 release_tolerance_m=rel, release_max_speed_m_s=max(release_max_speed_m_s, ks / 0.2),
                 placement_tolerance_m=placement_tolerance_m, sigma_xy_m=q.sigma_xy_m, sigma_z_m=q.sigma_z_m,
                 k_sigma=k_sigma, worst_release_error_m=rel + ks, quality_source=q.source)


def check_quality(g: Gates, pose_source: str) -> None:
    """Refuse (before arming) a vehicle whose estimate cannot place within the tolerance."""
    if g.worst_release_error_m is None:
        raise VehicleError(VehicleStatus.POSITION_QUALITY,
                           "the vehicle reports no position accuracy (no ODOMETRY covariance or ESTIMATOR_STATUS): "
                           "cannot tell whether it can place within "
                           f"{g.placement_tolerance_m * 100:.1f} cm; stream ODOMETRY from the autopilot, or set "
                           "require_position_quality=False to fly on the configured gates")
    if g.worst_release_error_m <= g.placement_tolerance_m + 1e-9:
        return
    need = g.placement_tolerance_m / (2 * g.k_sigma)
    grade = "GPS-grade" if g.sigma_xy_m > 0.1 else "decimetre-grade" if g.sigma_xy_m > 0.02 else "centimetre-grade"
    src = "" if pose_source == "vehicle" else f" (pose source {pose_source!r})"
    raise VehicleError(VehicleStatus.POSITION_QUALITY,
                       f"position estimate too coarse for a {g.placement_tolerance_m * 100:.1f} cm placement{src}: "
                       f"1-sigma {g.sigma_xy_m * 100:.1f} cm horizontal / {g.sigma_z_m * 100:.1f} cm vertical "
                       f"({grade}, from {g.quality_source}); the release could be off by "
                       f"{g.worst_release_error_m * 100:.1f} cm, and it needs a 1-sigma of at most {need * 100:.2f} cm. "
                       "Fly with external positioning - motion capture or VIO (--pose-source, e.g. udp-pose from a "
                       "mocap/VIO bridge; sitl-truth on PX4 SITL) - or RTK GPS; or accept a coarser placement "
                       "(--placement-tolerance). Nothing was armed.")


def quality_from_odometry(pose_covariance) -> PositionQuality | None:
    from .link import cov_diag
    d = cov_diag(pose_covariance)
    if d is None:
        return None
    return PositionQuality(math.sqrt(max(d[0], d[1])), math.sqrt(d[2]), "ODOMETRY covariance")


def quality_from_estimator_status(f: dict) -> PositionQuality | None:
    h, v = f.get("pos_horiz_accuracy"), f.get("pos_vert_accuracy")
    if h is None or v is None or not (math.isfinite(h) and math.isfinite(v)) or h <= 0:
        return None
    return PositionQuality(float(h), float(v), "ESTIMATOR_STATUS accuracy")
