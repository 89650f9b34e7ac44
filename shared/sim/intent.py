"""Where a simulated person means to walk: their own intended path and goal (:func:`intended_path`) — the planned
route, another roadmap's path, a wrong exit, or a recorded walk (:func:`recorded_path`) kept off the walls by the
walker's body."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from shared.sim.profiles import Profile, ProfileError

# (a, b, heading at a) → a path from a to b the walker fits (a SampledPath-like object with x, y)
Bridge = Callable[[tuple[float, float], tuple[float, float], float], Any]


@dataclass
class IntentPath:
    x: np.ndarray
    y: np.ndarray
    s: np.ndarray

    @classmethod
    def of(cls, path: Any) -> IntentPath:
        x = np.asarray(path.x, float)
        y = np.asarray(path.y, float)
        s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
        return cls(x, y, s)

    @property
    def length(self) -> float:
        return float(self.s[-1])


def _xy(fmap: Any, p: Any) -> tuple[float, float]:
    if isinstance(p, str):
        pl = fmap.place(p)
        return float(pl.x), float(pl.y)
    return float(p[0]), float(p[1])


def choose_wrong_goal(fmap: Any, start: Any, goal: Any, min_dist_m: float = 3.0) -> tuple[float, float]:
    """A wrong exit: the named place farthest from the goal among those ≥ min_dist_m from start and goal."""
    sx, sy = _xy(fmap, start)
    gx, gy = _xy(fmap, goal)
    cands = [(math.hypot(p.x - gx, p.y - gy), p) for p in fmap.places
             if math.hypot(p.x - sx, p.y - sy) >= min_dist_m and math.hypot(p.x - gx, p.y - gy) >= min_dist_m]  # fmt: skip
    if not cands:
        raise ProfileError(f"map {fmap.name!r} has no place that can be a wrong exit; give scenario.wrong_goal")
    p = max(cands, key=lambda c: c[0])[1]
    return float(p.x), float(p.y)


def _into(free: Any, pts: np.ndarray) -> np.ndarray:
    """Each point outside the region ``free`` moved to its nearest point in it."""
    import shapely

    out = pts.copy()
    inside = shapely.contains_xy(free, pts[:, 0], pts[:, 1])
    for i in np.flatnonzero(~inside):
        q = shapely.ops.nearest_points(free, shapely.Point(*pts[i]))[0]
        out[i] = (q.x, q.y)
    return out


def recorded_path(points: Any, ds: float = 0.1, min_step: float = 0.05, smooth_m: float = 0.6, free: Any = None,
                  bridge: Bridge | None = None) -> Any:
    """A recorded walk (N×2 positions, e.g. a 2.5 Hz track) as the person's own path: points closer than
    ``min_step`` dropped, resampled every ``ds`` by arc length, smoothed by a moving average over ``smooth_m``
    (the recording's jitter, not the person's way), heading and curvature from the smoothed curve. With ``free``
    (a shapely region: the free space shrunk by the walker's body) the path is moved into it before and after the
    smoothing: the person walked there without a walker; pushing one, they keep its body off the walls. With
    ``bridge`` too, gaps the walker does not fit are bypassed (:func:`bridge_narrows`)."""
    import shapely.ops  # noqa: F401 - nearest_points

    from shared.planning.sampling import SampledPath

    pts = np.asarray(points, float).reshape(-1, 2)
    keep = [0]
    for i in range(1, len(pts)):
        if math.hypot(*(pts[i] - pts[keep[-1]])) >= min_step:
            keep.append(i)
    pts = pts[keep]
    if len(pts) < 2:
        raise ProfileError("a recorded path needs at least 2 points more than 5 cm apart")
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    ss = np.arange(0.0, s[-1] + 1e-9, ds)
    x, y = np.interp(ss, s, pts[:, 0]), np.interp(ss, s, pts[:, 1])
    if free is not None and not free.is_empty:
        q = _into(free, np.column_stack([x, y]))
        x, y = q[:, 0], q[:, 1]
    k = max(1, int(round(smooth_m / ds / 2)))
    if len(ss) > 2 * k + 1:
        ker = np.ones(2 * k + 1) / (2 * k + 1)
        xs = np.convolve(np.pad(x, k, mode="edge"), ker, mode="valid")
        ys = np.convolve(np.pad(y, k, mode="edge"), ker, mode="valid")
        xs[0], ys[0], xs[-1], ys[-1] = x[0], y[0], x[-1], y[-1]  # the same start and end
        x, y = xs, ys
        if free is not None and not free.is_empty:
            q = _into(free, np.column_stack([x, y]))
            x, y = q[:, 0], q[:, 1]
    if free is not None and not free.is_empty and bridge is not None:
        x, y = bridge_narrows(x, y, free, bridge)
        ss = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
    th = np.unwrap(np.arctan2(np.gradient(y), np.gradient(x)))
    seg = np.maximum(np.hypot(np.gradient(x), np.gradient(y)), 1e-9)
    kap = np.gradient(th) / seg
    return SampledPath(s=ss, x=x, y=y, theta=th, kappa=kap)


def bridge_narrows(x: np.ndarray, y: np.ndarray, free: Any, bridge: Bridge,
                   tolerance_m: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """Where the recorded walk goes through a gap the walker does not fit (a step of it leaves ``free``, the
    free space shrunk by the walker's body, by more than ``tolerance_m``: moving each point into it cannot help
    there; a step between two points on a concave border cuts it by less), the stretch from the last point before
    to the first after is replaced by ``bridge(a, b, heading at a)`` — a path the walker fits, as a person pushing
    one would go round. Stretches it cannot bridge are kept as walked."""
    import shapely

    region = free.buffer(tolerance_m)  # a gap ``free`` does not join stays unjoined (an opening: erode, then grow)
    pts = np.column_stack([x, y])
    inside = shapely.contains_xy(region, x, y)
    segs = shapely.linestrings(np.stack([pts[:-1], pts[1:]], axis=1))
    bad = ~shapely.covered_by(segs, region)
    if not bad.any():
        return x, y
    runs: list[list[int]] = []  # [a, b]: points a and b inside, every step between them replaced
    for i in np.flatnonzero(bad):
        a, b = int(i), int(i) + 1
        while a > 0 and not inside[a]:
            a -= 1
        while b < len(x) - 1 and not inside[b]:
            b += 1
        if runs and a <= runs[-1][1]:
            runs[-1][1] = max(runs[-1][1], b)
        else:
            runs.append([a, b])
    out_x, out_y, last = [], [], 0
    for a, b in runs:
        heading = math.atan2(y[min(a + 1, len(y) - 1)] - y[max(a - 1, 0)], x[min(a + 1, len(x) - 1)] - x[max(a - 1, 0)])
        try:
            p = bridge((float(x[a]), float(y[a])), (float(x[b]), float(y[b])), heading)
        except Exception:  # noqa: BLE001 - PathError / PRMError: no way round, keep the walk as it was
            continue
        out_x.append(x[last:a])
        out_y.append(y[last:a])
        out_x.append(np.asarray(p.x, float)[:-1])
        out_y.append(np.asarray(p.y, float)[:-1])
        last = b
    out_x.append(x[last:])
    out_y.append(y[last:])
    bx, by = np.concatenate(out_x), np.concatenate(out_y)
    keep = np.concatenate([[True], np.hypot(np.diff(bx), np.diff(by)) > 1e-3])  # no repeated point where they join
    return bx[keep], by[keep]


def intended_path(profile: Profile, fmap: Any, start: Any, goal: Any, *, wrong_goal: Any = None,
                  theta0: float | None = None, person: int = 0, track: Any = None,
                  body_clearance_m: float = 0.0, bridge: Bridge | None = None) -> tuple[Any, tuple[float, float]]:
    """The person's own path and the goal they walk to (the wrong one for ``wrong_exit``; for ``track`` the
    recorded walk ``track`` (N×2) and its last point). ``person`` (the scenario seed) picks one person of the
    profile: an ``alternative`` person walks on their own roadmap, seed ``alt_seed + person``; a ``track`` person
    walks their recorded path moved ``body_clearance_m`` off the walls where it came closer (they walked it without a
    walker: the body of one, centred ahead of its rear axle, needs its radius plus that offset plus a margin), going
    round by ``bridge`` where a gap is narrower than that."""
    from shared.planning.paths import get_prm, plan_path

    if profile.intent == "track":
        if track is None or len(track) < 2:
            raise ProfileError(f"profile {profile.name!r} walks a recorded track: the scenario gives none (scenario.track)")
        free = fmap.inflated_free_space(body_clearance_m) if body_clearance_m > 0 else None
        path = recorded_path(track, free=free, bridge=bridge)
        return path, (float(path.x[-1]), float(path.y[-1]))
    s = _xy(fmap, start)
    g = _xy(fmap, goal)
    if profile.intent == "route":  # exactly the planned route (route_reference plans without a start heading)
        return plan_path(fmap, s, g), g
    if profile.intent == "alternative":
        prm = get_prm(fmap, seed=profile.alt_seed + int(person), clearance=profile.alt_clearance_m)
        return plan_path(prm, s, g, theta0=theta0), g
    if profile.wrong_goal is not None:
        wrong_goal = profile.wrong_goal
    wg = _xy(fmap, wrong_goal) if wrong_goal is not None else choose_wrong_goal(fmap, s, g)
    return plan_path(fmap, s, wg, theta0=theta0), wg
