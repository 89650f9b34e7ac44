"""Localisation: dead reckoning (paper eq. 1, unicycle) fused with floor-marker fixes (EKF).

State (x, y, θ) of the rear-axle midpoint. Prediction from rear-wheel travel increments
d_l, d_r: d = (d_l + d_r)/2, Δθ = (d_r − d_l)/T_r, x += d·cos(θ + Δθ/2), y += d·sin(θ + Δθ/2).
Process noise grows with the distance travelled. A marker observation is the marker's
pose in the robot frame (dx, dy, dθ); with the marker's map pose (m_x, m_y, m_θ):

    dx = cos θ (m_x − x) + sin θ (m_y − y)
    dy = −sin θ (m_x − x) + cos θ (m_y − y)
    dθ = m_θ − θ

Fixes failing a χ² gate are rejected (counted). With no initial pose the filter waits for
the first marker and initialises from it (inverse of the observation model).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shared.common.angles import wrap


@dataclass
class EKFParams:
    rear_track_m: float = 0.55
    odom_sigma_m: float = 0.01  # per metre travelled (fractional)
    odom_sigma_rad: float = 0.01  # per metre travelled
    floor_sigma_m: float = 1e-4  # per step
    gate_chi2: float = 16.0


class MarkerEKF:
    """The filter's state lives in plain floats (``_xs``: x, y, θ; ``_ps``: the covariance's upper triangle
    p00 p01 p02 p11 p12 p22): the prediction, run on every odometry sample, is the closed form of
    F·P·Fᵀ + Q in scalar arithmetic (a dozen numpy calls on 3 × 3 arrays cost ~5 × as much, ~90 µs when the
    process wakes from idle between samples). ``x`` and ``P`` give them as arrays; a marker fix (rare) uses them."""

    def __init__(self, params: EKFParams, markers: dict[int, tuple[float, float, float]]) -> None:
        self.p = params
        self.markers = markers
        self._xs = (0.0, 0.0, 0.0)
        self._ps = (1e3, 0.0, 0.0, 1e3, 0.0, 1e3)
        self.initialised = False
        self.accepted = 0
        self.rejected = 0
        self.unknown = 0

    @property
    def x(self) -> np.ndarray:
        """The state (x, y, θ) as a new array."""
        return np.array(self._xs, dtype=float)

    @x.setter
    def x(self, v: np.ndarray) -> None:
        self._xs = (float(v[0]), float(v[1]), float(v[2]))

    @property
    def P(self) -> np.ndarray:  # noqa: N802 - the filter's usual name
        """The covariance as a new 3 × 3 array."""
        a, b, c, d, e, f = self._ps
        return np.array([[a, b, c], [b, d, e], [c, e, f]])

    @P.setter
    def P(self, m: np.ndarray) -> None:  # noqa: N802
        m = np.asarray(m, dtype=float)
        m = 0.5 * (m + m.T)  # symmetric by construction
        self._ps = (float(m[0, 0]), float(m[0, 1]), float(m[0, 2]), float(m[1, 1]), float(m[1, 2]), float(m[2, 2]))

    def cov(self) -> list[float]:
        """The covariance row by row (9 floats), as a Pose carries it."""
        a, b, c, d, e, f = self._ps
        return [a, b, c, b, d, e, c, e, f]

    def init(self, x: float, y: float, theta: float, sigma: float = 0.05, sigma_theta: float | None = None) -> None:
        """Reset to (x, y, θ) with standard deviations ``sigma`` (x, y) and ``sigma_theta`` (default 2·sigma)."""
        st = 2 * sigma if sigma_theta is None else sigma_theta
        self._xs = (float(x), float(y), float(theta))
        self._ps = (float(sigma**2), 0.0, 0.0, float(sigma**2), 0.0, float(st**2))
        self.initialised = True

    def predict(self, d_left: float, d_right: float) -> tuple[float, float]:
        """Returns (d, Δθ) travelled. P ← F·P·Fᵀ + Q with F = [[1, 0, −d·sin μ], [0, 1, d·cos μ], [0, 0, 1]],
        Q = G·diag(σ_d², σ_θ²)·Gᵀ + 10⁻¹⁰·I, G = [[cos μ, 0], [sin μ, 0], [0, 1]], μ = θ + Δθ/2."""
        d = 0.5 * (d_left + d_right)
        dth = (d_right - d_left) / self.p.rear_track_m
        if not self.initialised:
            return d, dth
        x, y, th = self._xs
        mid = th + 0.5 * dth
        c, s = math.cos(mid), math.sin(mid)
        self._xs = (x + d * c, y + d * s, wrap(th + dth))
        a, b = -d * s, d * c  # F's third column
        ad = abs(d)
        sd = self.p.odom_sigma_m * ad + self.p.floor_sigma_m
        st = self.p.odom_sigma_rad * ad + self.p.floor_sigma_m
        sd2, st2 = sd * sd, st * st
        p00, p01, p02, p11, p12, p22 = self._ps
        r02 = p02 + a * p22  # (F·P)[0, 2]
        r12 = p12 + b * p22  # (F·P)[1, 2]
        self._ps = (
            p00 + a * p02 + a * r02 + c * c * sd2 + 1e-10,
            p01 + a * p12 + b * r02 + c * s * sd2,
            r02,
            p11 + b * p12 + b * r12 + s * s * sd2 + 1e-10,
            r12,
            p22 + st2 + 1e-10,
        )
        return d, dth

    def update_marker(self, marker_id: int, dx: float, dy: float, dtheta: float, sigma_m: float, sigma_rad: float) -> bool:
        m = self.markers.get(marker_id)
        if m is None:
            self.unknown += 1
            return False
        mx, my, mth = m
        if not self.initialised:
            th = wrap(mth - dtheta)
            c, s = math.cos(th), math.sin(th)
            x = mx - (c * dx - s * dy)
            y = my - (s * dx + c * dy)
            self.init(x, y, th, sigma=max(sigma_m, 0.02))
            self.accepted += 1
            return True
        x, y, th = self._xs
        c, s = math.cos(th), math.sin(th)
        ex, ey = mx - x, my - y
        h = np.array([c * ex + s * ey, -s * ex + c * ey, wrap(mth - th)])
        H = np.array(
            [[-c, -s, -s * ex + c * ey], [s, -c, -c * ex - s * ey], [0.0, 0.0, -1.0]],
        )
        z = np.array([dx, dy, dtheta])
        r = z - h
        r[2] = wrap(r[2])
        R = np.diag([sigma_m**2, sigma_m**2, sigma_rad**2])
        P = self.P
        S = H @ P @ H.T + R
        try:
            Si = np.linalg.inv(S)
        except np.linalg.LinAlgError:
            self.rejected += 1
            return False
        if float(r @ Si @ r) > self.p.gate_chi2:
            self.rejected += 1
            return False
        K = P @ H.T @ Si
        xn = self.x + K @ r
        xn[2] = wrap(xn[2])
        self.x = xn
        I_KH = np.eye(3) - K @ H
        self.P = I_KH @ P @ I_KH.T + K @ R @ K.T  # Joseph form
        self.accepted += 1
        return True

    @property
    def pose(self) -> tuple[float, float, float]:
        return self._xs
