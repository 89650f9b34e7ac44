"""Obstacle tracking for the perception service: detections → constant-velocity tracks with ids → obstacles.

- :class:`Detection`: a person seen at (x, y) in the map frame, with a radius and a position noise.
- :func:`relative_detections`: sensor-frame measurements (a range sensor on the walker) → map-frame
  detections through the walker's pose.
- :func:`cluster_scan` / :func:`scan_detections`: a planar laser scan (ranges + angles) → points in the map
  frame → points on a known wall dropped (``wall_filter_m``, when the map is known) → clusters split where
  consecutive points are farther apart than ``cluster_gap_m`` → clusters of at least ``cluster_min_points``
  and at most ``cluster_max_width_m`` wide are people: their centre (the points' centroid pushed back from the
  sensor by half the radius: a laser sees the near side of a body) and radius (≥ ``person_radius_m``).
- :class:`Tracker`: one Kalman filter per track over (x, y, vx, vy) with white-noise acceleration
  (``accel_sigma_mps2``); detections are associated greedily by distance to the tracks' predictions within
  ``gate_m``; an unmatched detection starts a tentative track, published once it has ``confirm_hits``
  detections; a track without a detection for ``track_timeout_s`` expires. At most ``max_tracks`` are kept
  and ``max_detections`` used per frame (the rest are counted in :attr:`Tracker.dropped`).
  :meth:`Tracker.obstacles` gives the confirmed tracks as :class:`~shared.bus.messages.DynamicObstacle`
  (position, velocity and their 4×4 covariance).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from shared.bus.messages import DynamicObstacle


@dataclass(frozen=True)
class Detection:
    x: float
    y: float
    radius: float = 0.3
    sigma: float = 0.08


@dataclass(frozen=True)
class TrackerParams:
    gate_m: float = 1.0
    confirm_hits: int = 2
    timeout_s: float = 0.6
    accel_sigma: float = 1.0
    meas_sigma: float = 0.08
    max_tracks: int = 64
    max_detections: int = 200
    init_speed_sigma: float = 1.0

    @classmethod
    def from_settings(cls, perception: Any) -> TrackerParams:
        p = perception
        return cls(gate_m=p.gate_m, confirm_hits=p.confirm_hits, timeout_s=p.track_timeout_s, accel_sigma=p.accel_sigma_mps2,
                   meas_sigma=p.meas_sigma_m, max_tracks=p.max_tracks, max_detections=p.max_detections)  # fmt: skip


def relative_detections(meas: Iterable[tuple[float, float]], pose: tuple[float, float, float], *, offset: float = 0.0,
                        radius: float = 0.3, sigma: float = 0.08) -> list[Detection]:  # fmt: skip
    """Measurements (dx forward, dy left) of a sensor ``offset`` ahead of the rear axle → map-frame detections."""
    x, y, th = pose
    c, s = math.cos(th), math.sin(th)
    out = []
    for dx, dy in meas:
        fx = dx + offset
        out.append(Detection(x + c * fx - s * dy, y + s * fx + c * dy, radius, sigma))
    return out


# ---------------------------------------------------------------------- laser scans
@dataclass(frozen=True)
class ScanParams:
    cluster_gap_m: float = 0.25
    cluster_min_points: int = 2
    cluster_max_width_m: float = 1.2
    wall_filter_m: float = 0.2
    person_radius_m: float = 0.3
    meas_sigma_m: float = 0.08

    @classmethod
    def from_settings(cls, perception: Any) -> ScanParams:
        p = perception
        return cls(cluster_gap_m=p.cluster_gap_m, cluster_min_points=p.cluster_min_points,
                   cluster_max_width_m=p.cluster_max_width_m, wall_filter_m=p.wall_filter_m,
                   person_radius_m=p.person_radius_m, meas_sigma_m=p.meas_sigma_m)  # fmt: skip


def scan_points(angles: Sequence[float], ranges: Sequence[float], range_min: float, range_max: float,
                pose: tuple[float, float, float], mount: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> np.ndarray:  # fmt: skip
    """The returns of a scan as map-frame points (N, 2), in beam order (no-return beams dropped)."""
    a = np.asarray(angles, float)
    r = np.asarray(ranges, float)
    ok = np.isfinite(r) & (r >= range_min) & (r < range_max)
    a, r = a[ok], r[ok]
    order = np.argsort(a, kind="stable")
    a, r = a[order], r[order]
    x, y, th = pose
    mx, my, mth = mount
    sx = x + math.cos(th) * mx - math.sin(th) * my
    sy = y + math.sin(th) * mx + math.cos(th) * my
    ang = th + mth + a
    return np.column_stack([sx + r * np.cos(ang), sy + r * np.sin(ang)])


def cluster_scan(points: np.ndarray, gap: float, min_points: int) -> list[np.ndarray]:
    """Consecutive points (beam order) closer than ``gap`` form a cluster; clusters of ≥ ``min_points``."""
    if len(points) == 0:
        return []
    step = np.hypot(*np.diff(points, axis=0).T) if len(points) > 1 else np.zeros(0)
    cuts = np.flatnonzero(step > gap) + 1
    return [c for c in np.split(points, cuts) if len(c) >= min_points]


def scan_detections(angles: Sequence[float], ranges: Sequence[float], range_min: float, range_max: float,
                    pose: tuple[float, float, float], mount: tuple[float, float, float], params: ScanParams,
                    walls: Any = None) -> tuple[list[Detection], int]:  # fmt: skip
    """People in a scan: (detections, clusters rejected as too wide). ``walls``: a
    :class:`shared.guidance.detour.WallCheck` of the map (points on its walls are dropped first)."""
    pts = scan_points(angles, ranges, range_min, range_max, pose, mount)
    if walls is not None and len(pts) and params.wall_filter_m > 0:
        pts = pts[walls.clearance(pts[:, 0], pts[:, 1]) > params.wall_filter_m]
    x, y, th = pose
    sx, sy = x + math.cos(th) * mount[0] - math.sin(th) * mount[1], y + math.sin(th) * mount[0] + math.cos(th) * mount[1]
    out, wide = [], 0
    for c in cluster_scan(pts, params.cluster_gap_m, params.cluster_min_points):
        width = float(np.hypot(*(c.max(axis=0) - c.min(axis=0))))
        if width > params.cluster_max_width_m:
            wide += 1
            continue
        cx, cy = c.mean(axis=0)
        radius = max(params.person_radius_m, 0.5 * width)
        d = math.hypot(cx - sx, cy - sy)
        if d > 1e-6:  # the laser sees the near side of a body: its centre lies further away
            cx, cy = cx + (cx - sx) / d * 0.5 * radius, cy + (cy - sy) / d * 0.5 * radius
        out.append(Detection(float(cx), float(cy), radius, params.meas_sigma_m))
    return out, wide


# ---------------------------------------------------------------------- the tracker
@dataclass
class Track:
    tid: str
    x: np.ndarray  # (4,) x, y, vx, vy
    P: np.ndarray  # (4, 4)
    t: float  # time of the state
    last_seen: float
    hits: int = 1
    radius: float = 0.3
    confirmed: bool = False


@dataclass
class Tracker:
    params: TrackerParams = field(default_factory=TrackerParams)
    prefix: str = "t"
    tracks: list[Track] = field(default_factory=list)
    next_id: int = 1
    dropped: int = 0  # detections beyond max_detections or beyond max_tracks
    expired: int = 0

    def _predict(self, tr: Track, t: float) -> tuple[np.ndarray, np.ndarray]:
        dt = max(0.0, t - tr.t)
        F = np.eye(4)
        F[0, 2] = F[1, 3] = dt
        q = self.params.accel_sigma**2
        G = np.array([[0.5 * dt * dt, 0.0], [0.0, 0.5 * dt * dt], [dt, 0.0], [0.0, dt]])
        return F @ tr.x, F @ tr.P @ F.T + q * (G @ G.T)

    def update(self, detections: Sequence[Detection], t: float) -> None:
        """One frame of detections at time ``t`` (seconds, any monotonic clock)."""
        p = self.params
        dets = list(detections)
        if len(dets) > p.max_detections:
            self.dropped += len(dets) - p.max_detections
            dets = dets[: p.max_detections]
        self.expire(t)
        preds = [self._predict(tr, t) for tr in self.tracks]
        pairs = []
        for i, (xp, _P) in enumerate(preds):
            for j, d in enumerate(dets):
                dist = math.hypot(d.x - xp[0], d.y - xp[1])
                if dist <= p.gate_m:
                    pairs.append((dist, i, j))
        pairs.sort()
        used_t: set[int] = set()
        used_d: set[int] = set()
        H = np.zeros((2, 4))
        H[0, 0] = H[1, 1] = 1.0
        for _dist, i, j in pairs:
            if i in used_t or j in used_d:
                continue
            used_t.add(i)
            used_d.add(j)
            tr, d = self.tracks[i], dets[j]
            xp, Pp = preds[i]
            R = np.eye(2) * max(d.sigma, 1e-3) ** 2
            S = H @ Pp @ H.T + R
            K = Pp @ H.T @ np.linalg.inv(S)
            tr.x = xp + K @ (np.array([d.x, d.y]) - H @ xp)
            tr.P = (np.eye(4) - K @ H) @ Pp
            tr.t = tr.last_seen = t
            tr.hits += 1
            tr.radius = 0.8 * tr.radius + 0.2 * d.radius
            if tr.hits >= p.confirm_hits:
                tr.confirmed = True
        for j, d in enumerate(dets):
            if j in used_d:
                continue
            if len(self.tracks) >= p.max_tracks:
                self.dropped += 1
                continue
            P0 = np.diag([d.sigma**2, d.sigma**2, p.init_speed_sigma**2, p.init_speed_sigma**2])
            tr = Track(f"{self.prefix}{self.next_id}", np.array([d.x, d.y, 0.0, 0.0]), P0, t, t, 1, d.radius)
            tr.confirmed = p.confirm_hits <= 1
            self.next_id += 1
            self.tracks.append(tr)

    def expire(self, t: float) -> list[str]:
        """Drop the tracks without a detection for ``timeout_s``; their ids."""
        gone = [tr.tid for tr in self.tracks if t - tr.last_seen > self.params.timeout_s]
        if gone:
            self.tracks = [tr for tr in self.tracks if tr.tid not in gone]
            self.expired += len(gone)
        return gone

    def confirmed(self) -> list[Track]:
        return [tr for tr in self.tracks if tr.confirmed]

    def obstacles(self, t: float, *, ttl_s: float, robot_id: str = "walker1", source: str = "") -> list[DynamicObstacle]:
        """The confirmed tracks predicted to ``t``, as obstacle messages."""
        out = []
        for tr in self.confirmed():
            x, P = self._predict(tr, t)
            if not (np.all(np.isfinite(x)) and np.all(np.isfinite(P))):
                continue
            v = np.clip(x[2:], -9.9, 9.9)
            cov = np.clip(0.5 * (P + P.T), -1e4, 1e4)
            out.append(DynamicObstacle(robot_id=robot_id, obstacle_id=tr.tid, x_m=float(x[0]), y_m=float(x[1]),
                                       radius_m=float(min(max(tr.radius, 0.05), 10.0)), ttl_s=ttl_s, vx_mps=float(v[0]),
                                       vy_mps=float(v[1]), cov=[float(c) for c in cov.ravel()], source=source[:32]))  # fmt: skip
        return out
