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
    def __init__(self, params: EKFParams, markers: dict[int, tuple[float, float, float]]) -> None:
        self.p = params
        self.markers = markers
        self.x = np.zeros(3)
        self.P = np.eye(3) * 1e3
        self.initialised = False
        self.accepted = 0
        self.rejected = 0
        self.unknown = 0

    def init(self, x: float, y: float, theta: float, sigma: float = 0.05, sigma_theta: float | None = None) -> None:
        """Reset to (x, y, θ) with standard deviations ``sigma`` (x, y) and ``sigma_theta`` (default 2·sigma)."""
        st = 2 * sigma if sigma_theta is None else sigma_theta
        self.x = np.array([x, y, theta], dtype=float)
        self.P = np.diag([sigma**2, sigma**2, st**2])
        self.initialised = True

    def predict(self, d_left: float, d_right: float) -> tuple[float, float]:
        """Returns (d, Δθ) travelled."""
        d = 0.5 * (d_left + d_right)
        dth = (d_right - d_left) / self.p.rear_track_m
        if not self.initialised:
            return d, dth
        x, y, th = self.x
        mid = th + 0.5 * dth
        self.x = np.array([x + d * math.cos(mid), y + d * math.sin(mid), wrap(th + dth)])
        F = np.array([[1.0, 0.0, -d * math.sin(mid)], [0.0, 1.0, d * math.cos(mid)], [0.0, 0.0, 1.0]])
        ad = abs(d)
        sd = self.p.odom_sigma_m * ad + self.p.floor_sigma_m
        st = self.p.odom_sigma_rad * ad + self.p.floor_sigma_m
        G = np.array([[math.cos(mid), 0.0], [math.sin(mid), 0.0], [0.0, 1.0]])
        Q = G @ np.diag([sd**2, st**2]) @ G.T + np.eye(3) * 1e-10
        self.P = F @ self.P @ F.T + Q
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
        x, y, th = self.x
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
        S = H @ self.P @ H.T + R
        try:
            Si = np.linalg.inv(S)
        except np.linalg.LinAlgError:
            self.rejected += 1
            return False
        if float(r @ Si @ r) > self.p.gate_chi2:
            self.rejected += 1
            return False
        K = self.P @ H.T @ Si
        self.x = self.x + K @ r
        self.x[2] = wrap(self.x[2])
        I_KH = np.eye(3) - K @ H
        self.P = I_KH @ self.P @ I_KH.T + K @ R @ K.T  # Joseph form
        self.accepted += 1
        return True

    @property
    def pose(self) -> tuple[float, float, float]:
        return float(self.x[0]), float(self.x[1]), float(self.x[2])
