"""Mission geometry for the controller: the per-cell reference of a Mission message.

``reference(x, y, θ)`` returns the reference (c*, θ*, κ*) for the walker's position:
the reference of its cell when the mission has one (route cells and the cells near the
route), otherwise that of the nearest route sample's cell. A dynamic obstacle near the
route adds a detour: a G2 clothoid from a route point before the obstacle, past its side
away from the route, to a route point after it (fixed end headings = the route's); while
the walker is on that stretch the detour's own heading and curvature are the reference.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
import shapely
from scipy.spatial import cKDTree
from shapely.geometry import Polygon

from shared.bus.messages import CellReference, Mission
from shared.common.angles import wrap

log = logging.getLogger("humanav.mission")


@dataclass(frozen=True)
class Reference:
    ix: int
    iy: int
    cls: str
    theta: float
    kappa: float
    deviation: float  # distance from the route (m)
    source: str  # "cell" | "nearest" | "detour"
    modes: tuple[tuple[str, float], ...] = ()  # the cell's accepted (class, θ) modes; () = none given

    def accepted_classes(self, heading: float, tol: float) -> set[str]:
        """Classes of the accepted modes whose heading is within ``tol`` of ``heading``
        ({cls} when the mission gives no modes for the cell)."""
        if not self.modes:
            return {self.cls}
        return {k for k, t in self.modes if abs(wrap(t - heading)) <= tol}


@dataclass
class Detour:
    i_in: int
    i_out: int
    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    kappa: np.ndarray
    tree: cKDTree


def _class_of_turn(dtheta: float, thr: float = 0.12) -> str:
    return "left" if dtheta > thr else "right" if dtheta < -thr else "straight"


class MissionGeometry:
    def __init__(self, m: Mission) -> None:
        if len(m.route_x_m) < 2:
            raise ValueError("mission route has fewer than 2 points")
        self.m = m
        self.cell_m = m.cell_m
        self.ox, self.oy = m.origin_x_m, m.origin_y_m
        self.cells: dict[tuple[int, int], CellReference] = {(c.ix, c.iy): c for c in m.cells}
        # per cell its accepted (class, θ) modes, built once (reference() runs twice per control step)
        self.modes: dict[tuple[int, int], tuple[tuple[str, float], ...]] = {
            (c.ix, c.iy): tuple((a.cls, a.theta_rad) for a in c.accepted) for c in m.cells
        }
        self.rx = np.asarray(m.route_x_m, float)
        self.ry = np.asarray(m.route_y_m, float)
        d = np.hypot(np.diff(self.rx), np.diff(self.ry))
        self.rs = np.concatenate([[0.0], np.cumsum(d)])
        if m.route_theta_rad:
            self.rth = np.asarray(m.route_theta_rad, float)
        else:
            th = np.arctan2(np.diff(self.ry), np.diff(self.rx))
            self.rth = np.concatenate([th, th[-1:]])
        self.rk = np.asarray(m.route_kappa_1pm, float) if m.route_kappa_1pm else np.zeros(len(self.rx))
        self.rth_unwrapped = np.unwrap(self.rth)
        self.tree = cKDTree(np.column_stack([self.rx, self.ry]))
        self.danger = [Polygon(r) for r in m.danger_zones if len(r) >= 3]
        for p in self.danger:
            shapely.prepare(p)
        self.detours: dict[str, Detour] = {}

    # ------------------------------------------------------------------ queries
    def cell_of(self, x: float, y: float) -> tuple[int, int]:
        return int(math.floor((x - self.ox) / self.cell_m)), int(math.floor((y - self.oy) / self.cell_m))

    def goal_distance(self, x: float, y: float) -> float:
        return math.hypot(x - self.m.goal_x_m, y - self.m.goal_y_m)

    def in_danger_zone(self, x: float, y: float) -> bool:
        return any(p.covers(shapely.Point(x, y)) for p in self.danger)

    def nearest(self, x: float, y: float) -> tuple[int, float]:
        dist, i = self.tree.query((x, y))
        return int(i), float(dist)

    def project(self, x: float, y: float) -> tuple[float, float]:
        """Continuous arc length of the walker's projection on the route, and its distance."""
        i, _ = self.nearest(x, y)
        best = (float(self.rs[i]), math.hypot(x - self.rx[i], y - self.ry[i]))
        for a in (i - 1, i):
            if a < 0 or a + 1 >= len(self.rx):
                continue
            ax, ay, bx, by = self.rx[a], self.ry[a], self.rx[a + 1], self.ry[a + 1]
            vx, vy = bx - ax, by - ay
            L2 = vx * vx + vy * vy
            if L2 < 1e-12:
                continue
            t = max(0.0, min(1.0, ((x - ax) * vx + (y - ay) * vy) / L2))
            px, py = ax + t * vx, ay + t * vy
            d = math.hypot(x - px, y - py)
            if d < best[1]:
                best = (float(self.rs[a] + t * math.sqrt(L2)), d)
        return best

    def signed_deviation(self, x: float, y: float) -> float:
        """Distance from the route, positive when the walker is left of it (seen along the route)."""
        s, d = self.project(x, y)
        th = float(np.interp(s, self.rs, self.rth_unwrapped))
        px, py = self.point_at(s)
        side = -math.sin(th) * (x - px) + math.cos(th) * (y - py)
        return d if side >= 0 else -d

    def point_at(self, s: float) -> tuple[float, float]:
        s = min(max(s, 0.0), float(self.rs[-1]))
        return float(np.interp(s, self.rs, self.rx)), float(np.interp(s, self.rs, self.ry))

    def lookahead_heading(self, x: float, y: float, lookahead: float) -> float:
        """Heading from the walker to the route point ``lookahead`` metres past its projection
        (interpolated along the route, so it varies smoothly as the walker moves)."""
        s, _ = self.project(x, y)
        px, py = self.point_at(s + lookahead)
        if math.hypot(px - x, py - y) < 1e-6:
            i, _ = self.nearest(x, y)
            return float(self.rth[i])
        return math.atan2(py - y, px - x)

    def route_heading_at(self, x: float, y: float, theta: float) -> tuple[float, float]:
        """The route's own heading and curvature at the walker's projection on it (on a detour
        around an obstacle: the detour's), the heading on the branch nearest ``theta``."""
        i, _ = self.nearest(x, y)
        for d in self.detours.values():
            if d.i_in <= i <= d.i_out:
                _dd, j = d.tree.query((x, y))
                return theta + wrap(float(d.theta[int(j)]) - theta), float(d.kappa[int(j)])
        s, _ = self.project(x, y)
        th = float(np.interp(s, self.rs, self.rth_unwrapped))
        return theta + wrap(th - theta), float(np.interp(s, self.rs, self.rk))

    def reference(self, x: float, y: float, theta: float) -> Reference:
        i, dev = self.nearest(x, y)
        for d in self.detours.values():
            if d.i_in <= i <= d.i_out:
                dd, j = d.tree.query((x, y))
                j = int(j)
                lo, hi = max(0, j - 6), min(len(d.theta) - 1, j + 6)
                ix, iy = self.cell_of(x, y)
                return Reference(ix, iy, _class_of_turn(float(d.theta[hi] - d.theta[lo])), float(d.theta[j]),
                                 float(d.kappa[j]), float(dd), "detour")  # fmt: skip
        ix, iy = self.cell_of(x, y)
        c = self.cells.get((ix, iy))
        src = "cell"
        if c is None:
            src = "nearest"
            c = self.cells.get(self.cell_of(float(self.rx[i]), float(self.ry[i])))
        if c is None:  # route sample without a cell reference: the route's own geometry
            lo, hi = max(0, i - 6), min(len(self.rth) - 1, i + 6)
            return Reference(ix, iy, _class_of_turn(float(self.rth[hi] - self.rth[lo])), float(self.rth[i]),
                             float(self.rk[i]), dev, "route")  # fmt: skip
        # the cell's θ* is a direction of travel; keep it on the branch nearest the walker
        th_ref = theta + wrap(c.theta_rad - theta)
        return Reference(ix, iy, c.cls, th_ref, c.kappa_1pm, dev, src, self.modes[(c.ix, c.iy)])

    # ------------------------------------------------------------------ obstacles
    def remove_obstacle(self, oid: str) -> None:
        self.detours.pop(oid, None)

    def add_obstacle(self, oid: str, ox: float, oy: float, radius: float, margin: float) -> bool:
        """Plan a detour around an obstacle near the route. Returns True if one was needed."""
        self.detours.pop(oid, None)
        clear = radius + margin
        dist = np.hypot(self.rx - ox, self.ry - oy)
        close = np.nonzero(dist < clear + 0.2)[0]
        if len(close) == 0:
            return False
        k = int(close[np.argmin(dist[close])])
        lead = clear + 1.5
        s_in = max(0.0, self.rs[close[0]] - lead)
        s_out = min(self.rs[-1], self.rs[close[-1]] + lead)
        i_in = int(np.searchsorted(self.rs, s_in))
        i_out = min(len(self.rs) - 1, int(np.searchsorted(self.rs, s_out)))
        if i_out - i_in < 2:
            return False
        t = self.rth[k]
        nx, ny = -math.sin(t), math.cos(t)  # left normal of the route at the closest point
        side = (ox - self.rx[k]) * nx + (oy - self.ry[k]) * ny  # > 0: obstacle left of the route
        sgn = -1.0 if side >= 0 else 1.0
        apex = (ox + sgn * nx * (clear + 0.25), oy + sgn * ny * (clear + 0.25))
        wp = np.array([[self.rx[i_in], self.ry[i_in]], apex, [self.rx[i_out], self.ry[i_out]]])
        try:
            from shared.planning.clothoid_spline import G2Spline

            sp = G2Spline.fit(wp, theta0=float(self.rth[i_in]), theta1=float(self.rth[i_out])).sample(0.1)
            x, y, th, kap = sp.x, sp.y, sp.theta, sp.kappa
        except Exception as exc:  # noqa: BLE001 - fall back to a smoothed polyline detour
            log.warning("clothoid detour failed (%s); using a smoothed polyline", exc)
            seg = np.linspace(0, 1, 20)
            x = np.concatenate([wp[0, 0] + (wp[1, 0] - wp[0, 0]) * seg, wp[1, 0] + (wp[2, 0] - wp[1, 0]) * seg])
            y = np.concatenate([wp[0, 1] + (wp[1, 1] - wp[0, 1]) * seg, wp[1, 1] + (wp[2, 1] - wp[1, 1]) * seg])
            th = np.unwrap(np.arctan2(np.gradient(y), np.gradient(x)))
            kap = np.gradient(th) / np.maximum(np.hypot(np.gradient(x), np.gradient(y)), 1e-6)
        self.detours[oid] = Detour(i_in, i_out, x, y, th, kap, cKDTree(np.column_stack([x, y])))
        return True
