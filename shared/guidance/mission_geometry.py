"""Mission geometry for the controller: the per-cell reference of a Mission message.

``reference(x, y, θ)`` returns the reference (c*, θ*, κ*) for the walker's position:
the reference of its cell when the mission has one (route cells and the cells near the
route); farther off, a way back to the route (straight, merging at 45°: source ``rejoin``);
for a mission without cell references, the route's own geometry. Dynamic obstacles in the way
get a detour (:mod:`shared.guidance.detour`: a G2 clothoid that keeps clear of the obstacles
and of the walls, planned by :meth:`MissionGeometry.plan_detour`); while the walker is on it,
the detour's own heading and curvature are the reference (``reference(..., detour=False)``
is the behavioural map's, which ε is taken against).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import Polygon

from shared.bus.messages import CellReference, Mission
from shared.common.angles import wrap
from shared.guidance.detour import Detour, DetourParams, DetourPlan, ObstacleTrack, RouteArrays, WallCheck, plan_detour


@dataclass(frozen=True)
class Reference:
    ix: int
    iy: int
    cls: str
    theta: float
    kappa: float
    deviation: float  # distance from the route (m)
    source: str  # "cell" | "rejoin" | "route" | "detour"
    modes: tuple[tuple[str, float], ...] = ()  # the cell's accepted (class, θ) modes; () = none given

    def accepted_classes(self, heading: float, tol: float) -> set[str]:
        """Classes of the accepted modes whose heading is within ``tol`` of ``heading``
        ({cls} when the mission gives no modes for the cell)."""
        if not self.modes:
            return {self.cls}
        return {k for k, t in self.modes if abs(wrap(t - heading)) <= tol}


def _class_of_turn(dtheta: float, thr: float = 0.12) -> str:
    return "left" if dtheta > thr else "right" if dtheta < -thr else "straight"


class MissionGeometry:
    """``walls``: the map's free space for checking detours (None: no detour is known to be safe)."""

    def __init__(self, m: Mission, walls: WallCheck | None = None, params: DetourParams | None = None) -> None:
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
        self.danger = [Polygon(r) for r in m.danger_zones if len(r) >= 3]
        for p in self.danger:
            shapely.prepare(p)
        self.walls = walls
        self.params = params or DetourParams()
        self.detours: dict[str, Detour] = {}  # at most one: the detour in force, by the ids of its obstacles
        self.conflicts: tuple[str, ...] = ()  # the obstacles in the way at the last plan
        clearance = None
        if walls is not None:
            bx = self.rx + self.params.body_offset * np.cos(self.rth)
            by = self.ry + self.params.body_offset * np.sin(self.rth)
            clearance = walls.clearance(bx, by)
        self.route = RouteArrays(self.rx, self.ry, self.rs, self.rth_unwrapped, self.rk, clearance)

    # ------------------------------------------------------------------ queries
    def cell_of(self, x: float, y: float) -> tuple[int, int]:
        return int(math.floor((x - self.ox) / self.cell_m)), int(math.floor((y - self.oy) / self.cell_m))

    def goal_distance(self, x: float, y: float) -> float:
        return math.hypot(x - self.m.goal_x_m, y - self.m.goal_y_m)

    def in_danger_zone(self, x: float, y: float) -> bool:
        return any(p.covers(shapely.Point(x, y)) for p in self.danger)

    def nearest(self, x: float, y: float) -> tuple[int, float]:
        """The route sample nearest (x, y) and its distance. A scan of the samples: for one point and a route of up
        to ~10,000 samples it is quicker than a k-d tree query (5–10 µs against 23 µs for a few hundred), and it
        gives the same sample and distance."""
        dx = self.rx - x
        dy = self.ry - y
        d2 = dx * dx + dy * dy
        i = int(d2.argmin())
        return i, math.sqrt(float(d2[i]))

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

    def detour_at(self, x: float, y: float, i: int | None = None) -> Detour | None:
        """The detour in force when the walker's nearest route sample (``i``, if already known) lies on its stretch."""
        if not self.detours:
            return None
        if i is None:
            i, _ = self.nearest(x, y)
        return next((d for d in self.detours.values() if d.i_in <= i <= d.i_out), None)

    def lookahead_heading(self, x: float, y: float, lookahead: float) -> float:
        """Heading from the walker to the route point ``lookahead`` metres past its projection
        (interpolated along the route, so it varies smoothly as the walker moves; on a detour,
        the detour's point)."""
        d = self.detour_at(x, y)
        if d is not None:
            _dd, j = d.tree.query((x, y))
            sd = float(d.s[int(j)]) + lookahead
            if sd <= float(d.s[-1]):
                px, py = float(np.interp(sd, d.s, d.x)), float(np.interp(sd, d.s, d.y))
                return math.atan2(py - y, px - x)
        s, _ = self.project(x, y)
        px, py = self.point_at(s + lookahead)
        if math.hypot(px - x, py - y) < 1e-6:
            i, _ = self.nearest(x, y)
            return float(self.rth[i])
        return math.atan2(py - y, px - x)

    def route_heading_at(self, x: float, y: float, theta: float) -> tuple[float, float]:
        """The route's own heading and curvature at the walker's projection on it (on a detour
        around an obstacle: the detour's), the heading on the branch nearest ``theta``."""
        d = self.detour_at(x, y)
        if d is not None:
            _dd, j = d.tree.query((x, y))
            return theta + wrap(float(d.theta[int(j)]) - theta), float(d.kappa[int(j)])
        s, _ = self.project(x, y)
        th = float(np.interp(s, self.rs, self.rth_unwrapped))
        return theta + wrap(th - theta), float(np.interp(s, self.rs, self.rk))

    def reference(self, x: float, y: float, theta: float, *, detour: bool = True) -> Reference:
        """The reference at the walker's position: on a detour in force the detour's (``detour=False``: the
        behavioural map's cell reference regardless)."""
        i, dev = self.nearest(x, y)
        d = self.detour_at(x, y, i) if detour else None
        if d is not None:
            dd, j = d.tree.query((x, y))
            j = int(j)
            lo, hi = max(0, j - 6), min(len(d.theta) - 1, j + 6)
            ix, iy = self.cell_of(x, y)
            return Reference(ix, iy, _class_of_turn(float(d.theta[hi] - d.theta[lo])), theta + wrap(float(d.theta[j]) - theta),
                             float(d.kappa[j]), float(dd), "detour")  # fmt: skip
        ix, iy = self.cell_of(x, y)
        c = self.cells.get((ix, iy))
        if c is None and self.cells:
            # beyond the route's neighbourhood: back to the route, merging at 45° (the point as far past the
            # walker's projection as the walker is from the route; towards the goal past the route's end)
            th = self.lookahead_heading(x, y, max(dev, 1e-3))
            th_ref = theta + wrap(th - theta)
            return Reference(ix, iy, "straight", th_ref, 0.0, dev, "rejoin", (("straight", th),))
        if c is None:  # a mission without cell references: the route's own geometry
            lo, hi = max(0, i - 6), min(len(self.rth) - 1, i + 6)
            return Reference(ix, iy, _class_of_turn(float(self.rth[hi] - self.rth[lo])), float(self.rth[i]),
                             float(self.rk[i]), dev, "route")  # fmt: skip
        # the cell's θ* is a direction of travel; keep it on the branch nearest the walker
        th_ref = theta + wrap(c.theta_rad - theta)
        return Reference(ix, iy, c.cls, th_ref, c.kappa_1pm, dev, "cell", self.modes[(c.ix, c.iy)])

    # ------------------------------------------------------------------ obstacles
    def plan_detour(self, x: float, y: float, v: float, obstacles: list[ObstacleTrack]) -> DetourPlan:
        """Plan (or keep, or drop) the detour for the walker at (x, y) moving at ``v`` among ``obstacles``,
        and put it in force (:func:`shared.guidance.detour.plan_detour`)."""
        s, _ = self.project(x, y)
        current = next(iter(self.detours.values()), None)
        plan = plan_detour(self.route, s_walker=s, x=x, y=y, v=v, obstacles=obstacles, params=self.params,
                           walls=self.walls, current=current, previous=self.conflicts)  # fmt: skip
        self.detours = {plan.detour.label: plan.detour} if plan.detour is not None else {}
        self.conflicts = plan.conflicts
        return plan

    def clear_detour(self) -> None:
        self.detours, self.conflicts = {}, ()
