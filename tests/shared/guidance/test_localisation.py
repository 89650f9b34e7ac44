"""The EKF's closed-form prediction against the matrix form it replaces, and its marker fix."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared.common.angles import wrap
from shared.guidance.localisation import EKFParams, MarkerEKF


def _matrix_predict(x: np.ndarray, P: np.ndarray, dl: float, dr: float, p: EKFParams) -> tuple[np.ndarray, np.ndarray]:
    """The textbook form: x' = f(x, u), P' = F P Fᵀ + G diag(σ_d², σ_θ²) Gᵀ + 10⁻¹⁰ I."""
    d, dth = 0.5 * (dl + dr), (dr - dl) / p.rear_track_m
    mid = x[2] + 0.5 * dth
    xn = np.array([x[0] + d * math.cos(mid), x[1] + d * math.sin(mid), wrap(x[2] + dth)])
    F = np.array([[1.0, 0.0, -d * math.sin(mid)], [0.0, 1.0, d * math.cos(mid)], [0.0, 0.0, 1.0]])
    sd = p.odom_sigma_m * abs(d) + p.floor_sigma_m
    st = p.odom_sigma_rad * abs(d) + p.floor_sigma_m
    G = np.array([[math.cos(mid), 0.0], [math.sin(mid), 0.0], [0.0, 1.0]])
    return xn, F @ P @ F.T + G @ np.diag([sd**2, st**2]) @ G.T + np.eye(3) * 1e-10


def test_closed_form_prediction_equals_the_matrix_form() -> None:
    rng = np.random.default_rng(3)
    params = EKFParams(odom_sigma_m=0.02, odom_sigma_rad=0.03)
    ekf = MarkerEKF(params, {})
    ekf.init(1.0, -2.0, 3.0, sigma=0.1, sigma_theta=0.2)
    A = rng.normal(size=(3, 3))
    ekf.P = A @ A.T + np.eye(3) * 0.01  # a full covariance, not just the diagonal init gives
    x, P = ekf.x, ekf.P
    for _ in range(500):
        dl, dr = rng.normal(0.005, 0.004, size=2)
        x, P = _matrix_predict(x, P, dl, dr, params)
        ekf.predict(dl, dr)
    np.testing.assert_allclose(ekf.x[:2], x[:2], rtol=0, atol=1e-12)
    assert abs(wrap(ekf.x[2] - x[2])) < 1e-12
    np.testing.assert_allclose(ekf.P, P, rtol=1e-12, atol=1e-15)
    assert np.array_equal(ekf.P, ekf.P.T)
    assert ekf.cov() == [float(v) for v in ekf.P.reshape(-1)]


def test_no_prediction_before_initialisation_and_a_fix_initialises() -> None:
    ekf = MarkerEKF(EKFParams(), {7: (2.0, 1.0, math.pi / 2)})
    assert ekf.predict(0.01, 0.01) == pytest.approx((0.01, 0.0))
    assert not ekf.initialised and ekf.pose == (0.0, 0.0, 0.0)
    assert ekf.update_marker(7, 1.0, 0.0, 0.0, 0.01, 0.01)  # the marker 1 m ahead, same heading
    assert ekf.initialised
    assert ekf.pose == pytest.approx((2.0, 0.0, math.pi / 2))  # facing +y, the marker 1 m ahead at (2, 1)


def test_a_consistent_fix_shrinks_the_covariance_and_a_wild_one_is_gated() -> None:
    ekf = MarkerEKF(EKFParams(), {1: (3.0, 0.0, 0.0)})
    ekf.init(0.0, 0.0, 0.0, sigma=0.2)
    before = np.trace(ekf.P)
    assert ekf.update_marker(1, 3.05, 0.02, 0.0, 0.02, 0.02)
    assert np.trace(ekf.P) < before and ekf.pose[0] == pytest.approx(-0.05, abs=0.01)
    assert not ekf.update_marker(1, 30.0, 5.0, 1.0, 0.02, 0.02)
    assert ekf.rejected == 1 and ekf.accepted == 1
