"""Simulated range sensing of the world's other people from the walker.

- :class:`RangeSensor` — what the perception service's ``sim`` source sees: each person whose centre is
  within ``range_m`` and ``±fov_rad/2`` of the sensor (``offset_m`` ahead of the rear axle, facing forward),
  not hidden by a wall (the segment sensor → centre crosses no wall of the map's free space) nor by a nearer
  person (whose angular half-width asin(r/d) covers the bearing), missed with probability ``dropout`` per
  frame, reported as its centre in the sensor frame (x forward, y left) with N(0, ``sigma_m``²) per axis.
- :func:`simulate_scan` — the raw alternative, a planar laser scan: rays from the sensor against the walls'
  segments and the people's discs, range noise N(0, σ²), no return beyond the range (``0.0``). The sim motor
  driver publishes it on ``scan`` when ``sim.laser_rate_hz`` > 0 (the ``scan`` source clusters and tracks it).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class RangeSensorParams:
    range_m: float = 8.0
    fov_rad: float = 4.71
    sigma_m: float = 0.05
    dropout: float = 0.1
    offset_m: float = 0.35
    occlusion: bool = True

    @classmethod
    def from_settings(cls, perception: Any) -> RangeSensorParams:
        p = perception
        return cls(range_m=p.range_m, fov_rad=p.fov_rad, sigma_m=p.sigma_m, dropout=p.dropout, offset_m=p.offset_m,
                   occlusion=p.occlusion)  # fmt: skip


class RangeSensor:
    """``walls``: a :class:`shared.guidance.detour.WallCheck` of the map (None: nothing occludes)."""

    def __init__(self, params: RangeSensorParams | None = None, walls: Any = None, seed: int = 0) -> None:
        self.p = params or RangeSensorParams()
        self.walls = walls
        self.rng = np.random.default_rng(seed)
        self.frames = 0
        self.seen = 0
        self.hidden = 0

    def sensor_pose(self, x: float, y: float, theta: float) -> tuple[float, float, float]:
        return x + self.p.offset_m * math.cos(theta), y + self.p.offset_m * math.sin(theta), theta

    def detect(self, x: float, y: float, theta: float, people: Sequence[Any]) -> list[tuple[str, float, float]]:
        """One frame from the walker's true pose: (id, dx, dy) of each person seen, in the sensor frame."""
        self.frames += 1
        p = self.p
        sx, sy, th = self.sensor_pose(x, y, theta)
        cand = []
        for q in people:
            dx, dy = q.x - sx, q.y - sy
            d = math.hypot(dx, dy)
            b = math.remainder(math.atan2(dy, dx) - th, 2 * math.pi)
            if d <= p.range_m and abs(b) <= p.fov_rad / 2 and d > 1e-3:
                cand.append((d, b, q))
        cand.sort(key=lambda c: c[0])
        out = []
        if cand and p.occlusion and self.walls is not None:
            ends = np.array([[c[2].x, c[2].y] for c in cand])
            starts = np.repeat([[sx, sy]], len(cand), axis=0)
            clear = self.walls.checker.segments_clear(starts, ends)
        else:
            clear = np.ones(len(cand), dtype=bool)
        for k, (_d, b, q) in enumerate(cand):
            if not clear[k] or (p.occlusion and any(
                    abs(math.remainder(b - b2, 2 * math.pi)) < math.asin(min(1.0, q2.radius / d2))
                    for d2, b2, q2 in cand[:k])):  # fmt: skip
                self.hidden += 1
                continue
            if p.dropout > 0 and self.rng.random() < p.dropout:
                continue
            c, s = math.cos(th), math.sin(th)
            ex, ey = q.x - sx, q.y - sy
            mx, my = c * ex + s * ey, -s * ex + c * ey
            if p.sigma_m > 0:
                mx, my = mx + float(self.rng.normal(0.0, p.sigma_m)), my + float(self.rng.normal(0.0, p.sigma_m))
            out.append((q.id, mx, my))
        self.seen += len(out)
        return out


def simulate_scan(segments: np.ndarray, people: Sequence[Any], pose: tuple[float, float, float], *, beams: int = 360,
                  fov_rad: float = 4.71, range_m: float = 10.0, sigma_m: float = 0.02, offset_m: float = 0.35,
                  rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """(angles in the sensor frame, ranges; 0.0 = no return) of a laser ``offset_m`` ahead of the rear axle.
    ``segments``: (M, 2, 2) wall segments (``FreeSpaceChecker.segments``)."""
    x, y, th = pose
    ox, oy = x + offset_m * math.cos(th), y + offset_m * math.sin(th)
    ang = np.linspace(-fov_rad / 2, fov_rad / 2, beams)
    wa = th + ang
    dx, dy = np.cos(wa), np.sin(wa)
    r = np.full(beams, np.inf)
    if len(segments):
        p0 = segments[:, 0]
        e = segments[:, 1] - segments[:, 0]
        wx, wy = p0[:, 0] - ox, p0[:, 1] - oy
        den = dx[:, None] * e[None, :, 1] - dy[:, None] * e[None, :, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (wx[None, :] * e[None, :, 1] - wy[None, :] * e[None, :, 0]) / den
            u = (wx[None, :] * dy[:, None] - wy[None, :] * dx[:, None]) / den
        hit = (np.abs(den) > 1e-12) & (t > 1e-6) & (u >= 0.0) & (u <= 1.0)
        r = np.minimum(r, np.where(hit, t, np.inf).min(axis=1))
    for q in people:
        cx, cy = q.x - ox, q.y - oy
        b = dx * cx + dy * cy
        disc = b * b - (cx * cx + cy * cy - q.radius**2)
        tq = np.where(disc >= 0, b - np.sqrt(np.maximum(disc, 0.0)), np.inf)
        r = np.minimum(r, np.where(tq > 1e-6, tq, np.inf))
    if sigma_m > 0:
        rng = rng or np.random.default_rng()
        r = r + rng.normal(0.0, sigma_m, beams)
    r = np.where(np.isfinite(r) & (r < range_m) & (r > 0), r, 0.0)
    return ang, r
