"""Reactive detours around dynamic obstacles: predict, check and choose one G2 clothoid detour (one algorithm).

:func:`plan_detour` takes the mission route (:class:`RouteArrays`), the walker now (its arc length on the
route, its position and speed), the tracked obstacles (:class:`ObstacleTrack`: position, velocity, radius),
the walls (:class:`WallCheck`: the map's free space, the same
:class:`~shared.planning.free_space.FreeSpaceChecker` as the paths) and :class:`DetourParams`, and returns a
:class:`DetourPlan`:

1. **Prediction.** The walker advances along its path (the route, or the detour in force) at
   v_p = max(v, ``min_speed``); each obstacle moves at constant velocity. The walker may arrive up to
   ``late_s`` later (people slow down near others) or ``early_s`` earlier than at v_p, so at each sample of
   the walker's path the obstacle is taken at every time of that band.
2. **Conflict.** A sample within ``horizon_m`` ahead whose footprint (a circle of ``body_radius`` centred
   ``body_offset`` ahead of the rear axle) comes closer than ``margin`` to an obstacle's disc: the obstacle
   conflicts (until its gap exceeds the margin by ``hysteresis_m``). No conflict: status ``clear`` and no
   detour — a detour in force is dropped as soon as its obstacles are out of the way (or gone), and the
   reference is the behavioural map's again. A detour in force whose obstacles are still in the way is kept
   while it stays safe, else replanned from the walker's point on it.
3. **Candidates.** From the walker's point on the route (or on the detour in force, with its heading there:
   no jump of the reference) through an apex beside the conflict — on either side, its lateral offset
   clearing the obstacle's predicted band by the footprint radius + ``margin`` + an extra — back to the route
   ``lead_out`` after the conflict with the route's heading there: a G2 clothoid spline
   (:class:`~shared.planning.clothoid_spline.G2Spline`, fixed end headings).
4. **Checks** of every sample: |κ| ≤ ``max_kappa``; the footprint inside the free space and at least
   ``body_radius + wall_margin`` from the walls (or as close as the route itself passes there, where the
   route is closer); a gap ≥ ``margin`` to every tracked obstacle over the time band, on the detour and on
   the first metres of the route after it. The first candidate that passes wins (the side of the detour in
   force first, then the side away from the obstacle's motion; the smaller offset; the shorter leads).
5. **No safe detour.** No candidate passes: status ``blocked``, the reason (how many candidates the walls,
   the obstacles or the curvature ruled out) and ``t_conflict``, when the walker going on along the route at
   v_p would first come within the margin; the guidance says so, and stops steering once that is near (see
   :mod:`shared.guidance.guidance`). Without a map (:class:`WallCheck`) no detour is known to be safe: an
   obstacle in conflict is always ``blocked``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

STATUSES = ("clear", "detour", "blocked")


@dataclass(frozen=True)
class DetourParams:
    body_radius: float = 0.33
    body_offset: float = 0.3
    margin: float = 0.5
    wall_margin: float = 0.1
    horizon_m: float = 6.0
    prediction_s: float = 6.0
    late_s: float = 1.0
    early_s: float = 0.3
    min_speed: float = 0.3
    max_kappa: float = 1.5
    ds: float = 0.1
    extras: tuple[float, ...] = (0.15, 0.45)
    leads_in: tuple[float, ...] = (2.0, 3.0)
    leads_out: tuple[float, ...] = (1.5, 2.5)
    rejoin_check_m: float = 1.5  # the route after the detour is checked this far too
    hysteresis_m: float = 0.15  # an obstacle in conflict stays so until its gap exceeds margin + this
    band_steps: int = 7

    @classmethod
    def from_settings(cls, settings: Any) -> DetourParams:
        c, w = settings.controller, settings.walker
        return cls(body_radius=w.body_radius_m, body_offset=w.body_offset_m, margin=c.obstacle_margin_m,
                   wall_margin=c.detour_wall_margin_m, horizon_m=c.detour_horizon_m, prediction_s=c.detour_prediction_s,
                   late_s=c.detour_late_s, early_s=c.detour_early_s, min_speed=c.detour_min_speed_mps,
                   max_kappa=c.detour_max_kappa_1pm)  # fmt: skip


@dataclass(frozen=True)
class ObstacleTrack:
    """An obstacle as the planner sees it: position, constant velocity, radius."""

    oid: str
    x: float
    y: float
    vx: float = 0.0
    vy: float = 0.0
    radius: float = 0.3


class WallCheck:
    """Distances to the walls of a map's free space (``shared.planning.free_space``, clearance 0)."""

    def __init__(self, fmap: Any) -> None:
        from shared.planning.free_space import free_space_checker

        self.checker = free_space_checker(fmap, 0.0)
        self.map_hash: str = fmap.content_hash()
        self.map_name: str = getattr(fmap, "name", "")

    def clearance(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Distance of each point to the nearest wall; negative (−distance) outside the free space."""
        x, y = np.asarray(x, float), np.asarray(y, float)
        d = self.checker.distance(np.column_stack([x, y]))
        inside = self.checker.inside(x, y)
        return np.where(inside, d, -d)


@dataclass
class RouteArrays:
    """The mission route sampled by arc length: x, y, s, θ (unwrapped), κ, and the footprint's wall clearance."""

    x: np.ndarray
    y: np.ndarray
    s: np.ndarray
    theta: np.ndarray
    kappa: np.ndarray
    clearance: np.ndarray | None = None  # footprint centre to the walls at each route sample (None: no map)

    @property
    def length(self) -> float:
        return float(self.s[-1])

    def at(self, s: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s = np.clip(np.asarray(s, float), 0.0, self.length)
        return np.interp(s, self.s, self.x), np.interp(s, self.s, self.y), np.interp(s, self.s, self.theta)

    def clearance_at(self, s: np.ndarray) -> np.ndarray:
        if self.clearance is None:
            return np.full(np.shape(s), np.inf)
        return np.interp(np.clip(s, 0.0, self.length), self.s, self.clearance)


@dataclass
class Detour:
    """A detour the reference follows: sampled rear-axle path from route arc length ``s_in`` to ``s_out``."""

    ids: tuple[str, ...]
    side: int  # +1: left of the route, −1: right
    s_in: float
    s_out: float
    i_in: int
    i_out: int
    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    kappa: np.ndarray
    s: np.ndarray  # own arc length from its start
    tree: cKDTree = field(repr=False)

    @property
    def label(self) -> str:
        return ",".join(self.ids)


@dataclass(frozen=True)
class DetourPlan:
    status: str  # one of STATUSES
    detour: Detour | None = None
    reason: str = ""
    conflicts: tuple[str, ...] = ()
    t_conflict: float = math.inf  # when the walker, going on along the route, would first come within the margin


# ---------------------------------------------------------------------- geometry helpers
def _body(x: np.ndarray, y: np.ndarray, th: np.ndarray, off: float) -> tuple[np.ndarray, np.ndarray]:
    return x + off * np.cos(th), y + off * np.sin(th)


_BANDS: dict[tuple[float, float, int], np.ndarray] = {}


def _band(p: DetourParams) -> np.ndarray:
    key = (p.early_s, p.late_s, p.band_steps)
    b = _BANDS.get(key)
    if b is None:
        b = _BANDS[key] = np.linspace(-p.early_s, p.late_s, p.band_steps)
    return b


def _gaps(bx: np.ndarray, by: np.ndarray, t: np.ndarray, obs: ObstacleTrack, p: DetourParams) -> np.ndarray:
    """Per sample: the smallest gap between the footprint and the obstacle's disc over the time band. A moving
    obstacle is not predicted beyond ``prediction_s``: samples the walker reaches later are not in conflict (inf)."""
    tt = np.maximum(t[:, None] + _band(p)[None, :], 0.0)
    ox = obs.x + obs.vx * tt
    oy = obs.y + obs.vy * tt
    d = np.hypot(ox - bx[:, None], oy - by[:, None]).min(axis=1) - obs.radius - p.body_radius
    if obs.vx != 0.0 or obs.vy != 0.0:
        d[t > p.prediction_s] = np.inf
    return d


def _route_samples(route: RouteArrays, s0: float, s1: float, ds: float) -> tuple[np.ndarray, ...]:
    s = np.arange(s0, max(s1, s0) + 1e-9, ds) if s1 > s0 else np.array([s0])
    x, y, th = route.at(s)
    return s, x, y, th


def _conflicts(bx: np.ndarray, by: np.ndarray, t: np.ndarray, obstacles: Sequence[ObstacleTrack], p: DetourParams,
               sticky: frozenset[str] = frozenset()) -> dict[str, tuple[int, float, int]]:  # fmt: skip
    """Obstacle id → (index of the worst sample, its gap, index of the first sample below the margin) for every
    obstacle whose gap falls below the margin (margin + ``hysteresis_m`` for those in ``sticky``, the conflicts
    of the last plan)."""
    out: dict[str, tuple[int, float, int]] = {}
    for o in obstacles:
        g = _gaps(bx, by, t, o, p)
        k = int(np.argmin(g))
        lim = p.margin + (p.hysteresis_m if o.oid in sticky else 0.0)
        if g[k] < lim:
            out[o.oid] = (k, float(g[k]), int(np.argmax(g < lim)))
    return out


# ---------------------------------------------------------------------- candidates
@dataclass
class _Candidate:
    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    kappa: np.ndarray
    s: np.ndarray


def _fit(wp: np.ndarray, th0: float, th1: float, ds: float) -> _Candidate | None:
    from shared.planning.clothoid_spline import G2Spline, SplineError

    try:
        spline = G2Spline.fit(wp, theta0=th0, theta1=th1)
        L = float(spline.length)
        s = np.arange(0.0, L, ds)
        s = np.append(s, L) if L - s[-1] > 1e-6 else s  # the end itself: it rejoins the route exactly, tangent to it
        x, y, th, k = spline.evaluate(s)
    except (SplineError, ValueError, RuntimeError):
        return None
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(k))):
        return None
    return _Candidate(np.asarray(x), np.asarray(y), np.asarray(th), np.asarray(k), s)


def _check(c: _Candidate, *, t0: float, v: float, s_start: float, s_end: float, route: RouteArrays,
           obstacles: Sequence[ObstacleTrack], walls: WallCheck | None, p: DetourParams) -> str:  # fmt: skip
    """'' when the candidate is safe, else what rules it out: 'curvature', 'walls' or 'obstacles'."""
    if np.abs(c.kappa).max() > p.max_kappa:
        return "curvature"
    bx, by = _body(c.x, c.y, c.theta, p.body_offset)
    # the first metres of the route after the detour: the walker goes on there
    rs, rx, ry, rth = _route_samples(route, s_end, min(route.length, s_end + p.rejoin_check_m), p.ds)
    rbx, rby = _body(rx, ry, rth, p.body_offset)
    if walls is not None:
        u = np.linspace(0.0, 1.0, len(bx))
        need = np.minimum(p.body_radius + p.wall_margin, route.clearance_at(s_start + u * (s_end - s_start)) - 0.02)
        if np.any(walls.clearance(bx, by) < np.maximum(need, 0.0)):
            return "walls"
    t = t0 + c.s / v
    tr = t[-1] + (rs - s_end) / v
    for o in obstacles:
        if _gaps(bx, by, t, o, p).min() < p.margin or _gaps(rbx, rby, tr, o, p).min() < p.margin:
            return "obstacles"
    return ""


def _plateau_clear(route: RouteArrays, walls: WallCheck, s0: float, s1: float, lat: float, p: DetourParams) -> bool:
    """The footprint ``lat`` beside the route from s0 to s1 keeps its wall clearance (the check of :func:`_check`)."""
    s = np.arange(s0, max(s1, s0) + 1e-9, 0.2)
    x, y, th = route.at(s)
    bx = x - lat * np.sin(th) + p.body_offset * np.cos(th)
    by = y + lat * np.cos(th) + p.body_offset * np.sin(th)
    need = np.minimum(p.body_radius + p.wall_margin, route.clearance_at(s) - 0.02)
    return bool(np.all(walls.clearance(bx, by) >= np.maximum(need, 0.0)))


def _lateral(route: RouteArrays, s: float, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Signed lateral offset (left positive) of points from the route's tangent at arc length s."""
    px, py, th = route.at(s)
    return -(x - px) * np.sin(th) + (y - py) * np.cos(th)


def _along(route: RouteArrays, s: float, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Offset of points along the route's tangent at arc length s."""
    px, py, th = route.at(s)
    return (x - px) * np.cos(th) + (y - py) * np.sin(th)


def plan_detour(route: RouteArrays, *, s_walker: float, x: float, y: float, v: float,
                obstacles: Sequence[ObstacleTrack], params: DetourParams, walls: WallCheck | None,
                current: Detour | None = None, previous: Sequence[str] = ()) -> DetourPlan:  # fmt: skip
    """The detour (or none, or why none is safe) for the walker now (see module docstring); ``previous``: the
    conflicts of the last plan (they need ``hysteresis_m`` more gap to clear)."""
    p = params
    vp = max(float(v), p.min_speed)
    live = {o.oid for o in obstacles}
    # ---- the detour in force: kept while safe, one of its obstacles tracked, and the route not yet rejoined
    on_current = False
    j0 = 0
    if current is not None and set(current.ids) & live and current.s_in - 0.5 <= s_walker < current.s_out - 0.2:
        dd, j = current.tree.query((x, y))
        j0 = int(j)
        on_current = dd < 1.5 and j0 < len(current.x) - 2
    # ---- conflicts along the route ahead
    s_hi = min(route.length, s_walker + p.horizon_m)
    rs, rx, ry, rth = _route_samples(route, s_walker, s_hi, p.ds)
    bx, by = _body(rx, ry, rth, p.body_offset)
    t = (rs - s_walker) / vp
    conf = _conflicts(bx, by, t, obstacles, p, frozenset(previous))
    if not conf:  # nothing in the way (any more): no detour, the reference is the behavioural map's again
        return DetourPlan("clear", None, "no obstacle in the way")
    t_conflict = float(min(t[k1] for _k, _g, k1 in conf.values()))
    if on_current and set(current.ids) & set(conf):  # type: ignore[union-attr]
        assert current is not None
        cur = _Candidate(current.x[j0:], current.y[j0:], current.theta[j0:], current.kappa[j0:], current.s[j0:] - current.s[j0])
        why = _check(cur, t0=0.0, v=vp, s_start=s_walker, s_end=current.s_out, route=route, obstacles=obstacles,
                     walls=walls, p=p)  # fmt: skip
        if not why:
            return DetourPlan("detour", current, f"detour around {current.label}", tuple(sorted(conf)), t_conflict)
    ids = tuple(sorted(conf))
    label = ",".join(ids)
    if walls is None:
        return DetourPlan("blocked", None, f"no safe detour around {label}: no map of this mission to check the walls", ids,
                          t_conflict)  # fmt: skip
    by_id = {o.oid: o for o in obstacles}
    s_c = {oid: float(rs[k]) + p.body_offset for oid, (k, _g, _k1) in conf.items()}  # where the footprint meets it
    # the obstacles' extent over the time band at their conflict: lateral (left positive) and along the route
    band = _band(p)
    lat_min, lat_max, lat_now, vlat = math.inf, -math.inf, 0.0, 0.0
    lon_min, lon_max = math.inf, -math.inf
    for oid, (k, _g, _k1) in conf.items():
        o = by_id[oid]
        tt = np.clip(t[k] + band, 0.0, None)
        ox, oy = o.x + o.vx * tt, o.y + o.vy * tt
        lat = _lateral(route, s_c[oid], ox, oy)
        lon = s_c[oid] + _along(route, s_c[oid], ox, oy)
        lat_min, lat_max = min(lat_min, float(lat.min()) - o.radius), max(lat_max, float(lat.max()) + o.radius)
        lon_min, lon_max = min(lon_min, float(lon.min()) - o.radius), max(lon_max, float(lon.max()) + o.radius)
        lat_now += float(lat.mean())
        _px, _py, th = route.at(s_c[oid])
        vlat += -o.vx * math.sin(float(th)) + o.vy * math.cos(float(th))
    # the footprint is body_offset ahead of the rear axle: the rear-axle path's plateau beside the obstacles
    half = 0.5 * (p.body_radius + p.margin)
    s_a1 = lon_min - half - p.body_offset
    s_a2 = lon_max + half - p.body_offset
    # side order: the detour in force's; else behind an obstacle crossing the route (the side it comes from),
    # else the side away from where it will be
    if current is not None and set(current.ids) & set(ids):
        sides = (current.side, -current.side)
    elif abs(vlat) > 0.3:
        sides = (-1, 1) if vlat > 0 else (1, -1)
    else:
        sides = (-1, 1) if lat_now >= 0 else (1, -1)
    rl = route.length
    fails: dict[str, int] = {}
    n_leads = len(p.leads_out) * (1 if on_current else len(p.leads_in))
    lat_start = float(_lateral(route, s_walker, np.array([current.x[j0]]), np.array([current.y[j0]]))[0]) if on_current else 0.0  # type: ignore[union-attr]
    for side in sides:
        for extra in p.extras:
            clr = p.body_radius + p.margin + extra
            lat_apex = lat_max + clr if side > 0 else lat_min - clr
            # cheap first: the plateau beside the obstacles must keep clear of the walls (no spline needed to say no)
            if walls is not None and not _plateau_clear(route, walls, max(s_a1, s_walker), s_a2, lat_apex, p):
                fails["walls"] = fails.get("walls", 0) + n_leads
                continue
            for lead_in in (p.leads_in if not on_current else (0.0,)):
                if on_current:
                    assert current is not None
                    start = (float(current.x[j0]), float(current.y[j0]))
                    th0, s_start, t0 = float(current.theta[j0]), s_walker, 0.0
                else:
                    s_start = max(s_walker, s_a1 - lead_in)
                    sx, sy, sth = route.at(s_start)
                    start, th0, t0 = (float(sx), float(sy)), float(sth), (s_start - s_walker) / vp
                for lead_out in p.leads_out:
                    s_end = min(rl, s_a2 + lead_out)
                    a1, a2 = max(s_a1, s_start + 0.5), min(s_a2, s_end - 0.5)
                    if a2 - a1 < 0.1:
                        fails["too short"] = fails.get("too short", 0) + 1
                        continue
                    # a lateral change ΔL over a length D with the route's heading at both ends needs |κ| ≥ 4ΔL/D²
                    k_min = max(4 * abs(lat_apex - lat_start) / (a1 - s_start) ** 2, 4 * abs(lat_apex) / (s_end - a2) ** 2)
                    if k_min > 1.2 * p.max_kappa:
                        fails["curvature"] = fails.get("curvature", 0) + 1
                        continue
                    apexes = []
                    for sa in (a1, a2):
                        ax, ay, ath = route.at(sa)
                        apexes.append((float(ax - lat_apex * math.sin(ath)), float(ay + lat_apex * math.cos(ath))))
                    ex, ey, eth = route.at(s_end)
                    wp = np.array([start, *apexes, (float(ex), float(ey))])
                    th1 = th0 + math.remainder(float(eth) - th0, 2 * math.pi)  # the end heading on the start's branch
                    cand = _fit(wp, th0, th1, p.ds)
                    if cand is None:
                        fails["spline"] = fails.get("spline", 0) + 1
                        continue
                    why = _check(cand, t0=t0, v=vp, s_start=s_start, s_end=s_end, route=route, obstacles=obstacles,
                                 walls=walls, p=p)  # fmt: skip
                    if why:
                        fails[why] = fails.get(why, 0) + 1
                        continue
                    i_in = int(np.searchsorted(route.s, s_start))
                    i_out = min(len(route.s) - 1, int(np.searchsorted(route.s, s_end)))
                    d = Detour(ids, side, s_start, s_end, i_in, i_out, cand.x, cand.y, cand.theta, cand.kappa, cand.s,
                               cKDTree(np.column_stack([cand.x, cand.y])))  # fmt: skip
                    return DetourPlan("detour", d, f"detour around {label}", ids, t_conflict)
    why = ", ".join(f"{k} ({n})" for k, n in sorted(fails.items(), key=lambda kv: -kv[1]))
    return DetourPlan("blocked", None, f"no safe detour around {label}: ruled out by {why or 'nothing to try'}", ids,
                      t_conflict)  # fmt: skip
