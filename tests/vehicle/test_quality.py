"""vehicle/quality.py: the estimate's covariance -> settle / release gates, and the refusal before
arming when the estimate cannot support the placement tolerance. Pure; no vehicle."""
from __future__ import annotations

import math

import pytest

from vehicle.quality import (PositionQuality, check_quality, derive_gates, quality_from_estimator_status,
                             quality_from_odometry)
from vehicle.safety import VehicleError
from vehicle.status import VehicleStatus

CONFIGURED = dict(approach_tolerance_m=0.05, approach_max_speed_m_s=0.1, release_tolerance_m=0.01,
                  release_max_speed_m_s=0.05, placement_tolerance_m=0.03, k_sigma=2.0)


def cov21(var_x, var_y, var_z):
    c = [0.0] * 21
    c[0], c[6], c[11] = var_x, var_y, var_z
    return c


def test_a_mocap_grade_estimate_keeps_the_configured_gates():
    g = derive_gates(PositionQuality(0.002, 0.002, "ODOMETRY covariance"), **CONFIGURED)
    assert (g.approach_tolerance_m, g.release_tolerance_m) == (0.05, 0.01)
    assert (g.approach_max_speed_m_s, g.release_max_speed_m_s) == (0.1, 0.05)
    assert g.worst_release_error_m == pytest.approx(0.01 + 2 * 0.002)
    check_quality(g, "sitl-truth")  # fits 3 cm: no refusal


def test_gates_widen_to_k_sigma_of_the_worst_axis():
    # 7 mm vertical is the worst axis: 2 sigma = 14 mm is wider than the 1 cm release gate
    g = derive_gates(PositionQuality(0.004, 0.007, "ODOMETRY covariance"), **CONFIGURED)
    assert g.release_tolerance_m == pytest.approx(0.014)
    assert g.approach_tolerance_m == pytest.approx(max(0.05, 2 * 0.014))
    assert g.release_max_speed_m_s == pytest.approx(max(0.05, 0.014 / 0.2))
    assert g.approach_max_speed_m_s == pytest.approx(max(0.1, 0.014 / 0.1))
    assert g.worst_release_error_m == pytest.approx(0.028)
    check_quality(g, "vehicle")  # 2.8 cm still fits 3 cm


def test_an_estimate_that_cannot_support_the_tolerance_is_refused_with_the_numbers_and_the_fix():
    g = derive_gates(PositionQuality(0.212, 0.314, "ODOMETRY covariance"), **CONFIGURED)
    with pytest.raises(VehicleError) as e:
        check_quality(g, "vehicle")
    assert e.value.vehicle_status == VehicleStatus.POSITION_QUALITY
    msg = e.value.message
    assert "3.0 cm placement" in msg and "21.2 cm horizontal / 31.4 cm vertical" in msg and "GPS-grade" in msg
    assert "at most 0.75 cm" in msg  # tolerance / (2k): what 1-sigma would do
    for fix in ("motion capture", "VIO", "RTK", "--placement-tolerance", "Nothing was armed"):
        assert fix in msg


def test_just_over_the_tolerance_is_refused_just_under_is_not():
    ok = derive_gates(PositionQuality(0.0074, 0.0074, "x"), **CONFIGURED)   # 2*1.48 cm = 2.96 cm
    check_quality(ok, "vehicle")
    over = derive_gates(PositionQuality(0.0076, 0.0076, "x"), **CONFIGURED)  # 3.04 cm
    with pytest.raises(VehicleError, match="decimetre-grade|centimetre-grade"):
        check_quality(over, "udp-pose")


def test_no_accuracy_report_is_refused_and_says_how_to_fly_anyway():
    g = derive_gates(None, **CONFIGURED)
    assert g.sigma_xy_m is None and g.release_tolerance_m == 0.01 and g.quality_source == "none"
    with pytest.raises(VehicleError) as e:
        check_quality(g, "vehicle")
    assert e.value.vehicle_status == VehicleStatus.POSITION_QUALITY
    assert "ODOMETRY" in e.value.message and "require_position_quality=False" in e.value.message


def test_quality_from_odometry_takes_the_worst_horizontal_axis():
    q = quality_from_odometry(cov21(0.01 ** 2, 0.02 ** 2, 0.03 ** 2))
    assert (q.sigma_xy_m, q.sigma_z_m) == (pytest.approx(0.02), pytest.approx(0.03))
    assert q.source.startswith("ODOMETRY") and q.sigma_m == pytest.approx(0.03)
    assert quality_from_odometry(cov21(math.nan, 0.0, 0.0)) is None  # PX4 sends NaN when it has none
    assert quality_from_odometry(None) is None and quality_from_odometry([0.1] * 5) is None


def test_quality_from_estimator_status_needs_finite_positive_accuracies():
    q = quality_from_estimator_status({"pos_horiz_accuracy": 0.3, "pos_vert_accuracy": 0.5})
    assert (q.sigma_xy_m, q.sigma_z_m) == (0.3, 0.5) and q.source.startswith("ESTIMATOR_STATUS")
    assert quality_from_estimator_status({"pos_horiz_accuracy": 0.0, "pos_vert_accuracy": 0.5}) is None
    assert quality_from_estimator_status({"pos_horiz_accuracy": math.inf, "pos_vert_accuracy": 0.5}) is None
    assert quality_from_estimator_status({}) is None
