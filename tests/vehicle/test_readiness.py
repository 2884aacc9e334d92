"""The position-quality verdict an operator reads before confirming (vehicle/readiness.py)."""
from __future__ import annotations

from vehicle.profile import load_profile
from vehicle.quality import PositionQuality
from vehicle.readiness import position_report


def test_mocap_grade_estimate_supports_the_tolerance():
    r = position_report(PositionQuality(0.004, 0.005, "ODOMETRY covariance"), load_profile("px4-sitl"), 0.1)
    assert r["supports_tolerance"] is True and r["fix"] is None
    assert r["source"] == "ODOMETRY covariance" and r["pose_source"] == "sitl-truth"
    assert r["covariance_diag_m2"] == [1.6e-05, 1.6e-05, 2.5e-05]
    assert r["placement_tolerance_m"] == 0.03 and r["worst_release_error_m"] <= 0.03


def test_gps_grade_estimate_is_refused_naming_the_fix():
    r = position_report(PositionQuality(0.21, 0.31, "ODOMETRY covariance"), load_profile("sim"))
    assert r["supports_tolerance"] is False
    assert "GPS-grade" in r["fix"] and "pose_source" in r["fix"] and "placement.tolerance_m" in r["fix"]
    assert r["max_sigma_m"] == 0.0075


def test_no_estimate_yet_says_so():
    r = position_report(None, load_profile("sim"))
    assert r["supports_tolerance"] is None and "ODOMETRY" in r["fix"]
