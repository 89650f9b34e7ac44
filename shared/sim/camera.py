"""Floor marker camera model: which ArUco floor markers the walker's camera sees, with noise.

The camera sits ``offset_m`` ahead of the rear axle, looking forward and down. A marker is
visible when its centre is within ``range_m`` of the camera and within ``±fov_rad/2`` of
the walker's heading (seen from the camera). Each visible marker is missed with
probability ``dropout`` per frame; the others are reported as the marker's pose in the
robot frame (rear-axle midpoint, x forward), the observation model of
:class:`shared.guidance.localisation.MarkerEKF`:

    dx = cos θ (m_x − x) + sin θ (m_y − y) + n_x,   dy = −sin θ (m_x − x) + cos θ (m_y − y) + n_y,
    dθ = wrap(m_θ − θ) + n_θ,     n_x, n_y ~ N(0, σ_m²),  n_θ ~ N(0, σ_θ²).

Frames come at ``rate_hz``: :meth:`FloorCamera.step` accumulates time and returns the
sightings of the frames due (usually zero or one).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from shared.common.angles import wrap, wrap_array


@dataclass(frozen=True)
class CameraParams:
    range_m: float = 1.0
    fov_rad: float = 1.2
    dropout: float = 0.1
    sigma_m: float = 0.02
    sigma_rad: float = 0.02
    rate_hz: float = 15.0
    offset_m: float = 0.35

    @classmethod
    def from_settings(cls, sim: object) -> CameraParams:
        """From ``settings.sim``: each field is ``camera_<field>`` there."""
        return cls(**{f: getattr(sim, f"camera_{f}") for f in cls.__dataclass_fields__})


@dataclass(frozen=True)
class Sighting:
    """One marker in the robot frame, with the standard deviations the camera reports."""

    marker_id: int
    dx_m: float
    dy_m: float
    dtheta_rad: float
    sigma_m: float
    sigma_rad: float


class FloorCamera:
    def __init__(self, markers: Iterable[object], params: CameraParams | None = None, seed: int = 0) -> None:
        ms = list(markers)
        self.p = params or CameraParams()
        self.ids = np.array([int(m.id) for m in ms], dtype=int)  # type: ignore[attr-defined]
        self.xy = np.array([[m.x, m.y] for m in ms], dtype=float).reshape(-1, 2)  # type: ignore[attr-defined]
        self.th = np.array([m.theta for m in ms], dtype=float)  # type: ignore[attr-defined]
        self.rng = np.random.default_rng(seed)
        self._t = 0.0
        self.frames = 0
        self.seen = 0

    def visible(self, x: float, y: float, theta: float) -> np.ndarray:
        """Indices of the markers in the camera's view from pose (x, y, θ) (no dropout)."""
        if len(self.ids) == 0:
            return np.zeros(0, dtype=int)
        cx, cy = x + self.p.offset_m * math.cos(theta), y + self.p.offset_m * math.sin(theta)
        d = self.xy - (cx, cy)
        dist = np.hypot(d[:, 0], d[:, 1])
        bearing = np.arctan2(d[:, 1], d[:, 0]) - theta
        bearing = wrap_array(bearing)
        ok = (dist <= self.p.range_m) & ((np.abs(bearing) <= self.p.fov_rad / 2) | (dist < 0.05))
        return np.nonzero(ok)[0]

    def observe(self, x: float, y: float, theta: float) -> list[Sighting]:
        """One frame: the visible markers minus dropouts, with noise."""
        self.frames += 1
        out: list[Sighting] = []
        c, s = math.cos(theta), math.sin(theta)
        p = self.p
        for i in self.visible(x, y, theta):
            if p.dropout > 0 and self.rng.random() < p.dropout:
                continue
            ex, ey = self.xy[i, 0] - x, self.xy[i, 1] - y
            dx = c * ex + s * ey + self.rng.normal(0.0, p.sigma_m) if p.sigma_m > 0 else c * ex + s * ey
            dy = -s * ex + c * ey + self.rng.normal(0.0, p.sigma_m) if p.sigma_m > 0 else -s * ex + c * ey
            dth = wrap(float(self.th[i]) - theta + (self.rng.normal(0.0, p.sigma_rad) if p.sigma_rad > 0 else 0.0))
            out.append(Sighting(int(self.ids[i]), float(dx), float(dy), dth, max(p.sigma_m, 0.005), max(p.sigma_rad, 0.005)))
        self.seen += len(out)
        return out

    def step(self, dt: float, x: float, y: float, theta: float) -> list[Sighting]:
        """Advance time by ``dt``; returns the sightings of the frame(s) due, if any."""
        self._t += dt
        period = 1.0 / self.p.rate_hz
        out: list[Sighting] = []
        if self._t >= period - 1e-9:
            self._t = max(0.0, self._t - period) % period
            out = self.observe(x, y, theta)
        return out
