"""What an operator reads before confirming: is the vehicle's position estimate good enough for the
profile's placement tolerance, and if not, what to fix. Pure; the numbers are vehicle/quality.py's.
"""
from __future__ import annotations

from typing import Any

from .quality import PositionQuality, derive_gates


def position_report(quality: PositionQuality | None, profile, quality_age_s: float | None = None) -> dict[str, Any]:
    """`quality`: the vehicle's latest estimate (None: none reported yet). The verdict is the one the
    executor applies before arming (release gate + k sigma <= tolerance)."""
    pl = profile.placement
    g = derive_gates(quality, approach_tolerance_m=pl.settle.tolerance_m, approach_max_speed_m_s=pl.settle.max_speed_m_s,
                     release_tolerance_m=pl.release.tolerance_m, release_max_speed_m_s=pl.release.max_speed_m_s,
                     placement_tolerance_m=pl.tolerance_m, k_sigma=pl.gate_sigma_k)
    need_sigma_m = pl.tolerance_m / (2 * pl.gate_sigma_k)
    out: dict[str, Any] = {"pose_source": profile.pose_source.name, "source": None, "sigma_xy_m": None, "sigma_z_m": None,
                           "covariance_diag_m2": None, "age_s": None if quality_age_s is None else round(quality_age_s, 3),
                           "placement_tolerance_m": pl.tolerance_m, "worst_release_error_m": None,
                           "max_sigma_m": round(need_sigma_m, 5), "supports_tolerance": None, "enforced": pl.require_position_quality,
                           "fix": None}
    if quality is None:
        out["fix"] = ("the vehicle reports no position accuracy yet (no ODOMETRY covariance or ESTIMATOR_STATUS): "
                      "check that the autopilot streams ODOMETRY, and that the profile's pose source "
                      f"({profile.pose_source.name!r}) feeds it")
        return out
    s_xy, s_z = quality.sigma_xy_m, quality.sigma_z_m
    out.update(source=quality.source, sigma_xy_m=round(s_xy, 5), sigma_z_m=round(s_z, 5),
               covariance_diag_m2=[round(s_xy ** 2, 8), round(s_xy ** 2, 8), round(s_z ** 2, 8)],
               worst_release_error_m=round(g.worst_release_error_m, 5))
    ok = g.worst_release_error_m <= pl.tolerance_m + 1e-9
    out["supports_tolerance"] = ok
    if not ok:
        grade = "GPS-grade" if s_xy > 0.1 else "decimetre-grade" if s_xy > 0.02 else "centimetre-grade"
        out["fix"] = (f"position estimate too coarse for the profile's {pl.tolerance_m * 100:.1f} cm placement: 1-sigma "
                      f"{s_xy * 100:.1f} cm horizontal / {s_z * 100:.1f} cm vertical ({grade}, from {quality.source}); "
                      f"the release could be off by {g.worst_release_error_m * 100:.1f} cm, it needs a 1-sigma of at most "
                      f"{need_sigma_m * 100:.2f} cm. Fly with external positioning - motion capture or VIO (the "
                      "profile's [pose_source]: udp-pose from a mocap/VIO bridge; sitl-truth on PX4 SITL, then "
                      "POST /api/v1/vehicle/setup) - or RTK GPS; or a coarser placement.tolerance_m in the profile")
    return out
