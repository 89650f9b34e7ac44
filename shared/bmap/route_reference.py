"""Route reference: what the controller should expect in every cell of one route.

For a start p0 and a destination pf (a point or a named place):

1. the ideal path = the roadmap shortest path smoothed by the G2 clothoid spline, with the
   same code as the synthetic path generator (:func:`shared.planning.paths.plan_path`);
2. per cell the route crosses, the route's own behaviour: class (the argmax of the mean
   class probabilities of the route windows ending in the cell, classified with the
   behavioural map's model; cells before the first window take the first window's), heading
   θ (circular mean of the route's headings in the cell) and curvature κ (their mean);
3. matched to the nearest mode (in θ) of the same class in that cell of the behavioural map
   → reference (c*, θ*, κ*, z*, support = the mode's prior). A cell without such a mode
   within ``settings.bmap.match_tolerance_rad`` of the route's heading keeps the route's own
   θ, κ and mean latent with support 0 (following a population mode that disagrees with the
   ideal path would steer the person off it);
4. cells within ``settings.bmap.near_route_cells`` (Chebyshev) of the route that it does not
   cross inherit the reference of the nearest route cell, with ``distance_cells`` = k, so a
   person who drifts off the route still has a reference;
5. per cell (route or near), the *accepted modes* (class, θ): the cell's own behaviour modes
   that are goal-directed — heading within ``settings.bmap.accept_tolerance_rad`` of the route's
   heading there (its mean over the cell on the route, at the nearest route sample off it) or of
   the cell's own direction to the goal (its shortest roadmap path pulled taut,
   :meth:`shared.planning.prm.PRM.goal_headings`), prior ≥ ``accept_min_prior`` — plus, on the route,
   the route's own (class, heading). People reach a destination through a cell in more than
   one human way (a gentle curve or straight on across an open hall, a turn begun earlier or
   later); with ``controller.accept_modes`` the controller's ε sums the confidence of the
   classes of the accepted modes whose heading matches the walker's.

Destinations in a wall, outside the map, unreachable, or unknown place names raise
:class:`RouteError` with ``kind`` in :data:`ROUTE_ERROR_KINDS`. Compatibility of the map with
the behavioural map is the caller's business (:meth:`BehaviouralMap.load` with ``fmap``
checks it); the mission carries the hash of the map the route was planned on.
"""

from __future__ import annotations

import math
import threading
import weakref
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import shapely
from scipy.spatial import cKDTree

from shared.behaviour.windows import CLASSES
from shared.bmap.artefact import BehaviouralMap, BehaviouralMapError, model_identity
from shared.bmap.circular import angle_diff
from shared.bmap.grid import cell_index
from shared.bmap.records import path_windows_in_cells
from shared.maps.model import FloorMap, MapError
from shared.planning.sampling import SampledPath

ROUTE_ERROR_KINDS = ("in_wall", "outside", "unreachable", "unknown_place")
MAX_ROUTE_POINTS = 2000

__all__ = ["ROUTE_ERROR_KINDS", "CellRef", "RouteError", "RouteReference", "cell_index", "route_reference"]


class RouteError(ValueError):
    """No route: ``kind`` is one of "in_wall", "outside", "unreachable", "unknown_place"."""

    def __init__(self, kind: str, message: str) -> None:
        if kind not in ROUTE_ERROR_KINDS:
            raise ValueError(f"unknown RouteError kind {kind!r}")
        self.kind = kind
        super().__init__(message)


@dataclass(frozen=True)
class CellRef:
    """Reference of one cell (field names as in :class:`shared.bus.messages.CellReference`)."""

    ix: int
    iy: int
    cls: str
    theta: float  # θ*, rad
    kappa: float  # κ*, 1/m
    z: tuple[float, ...]  # z*, the matched mode's latent centroid
    support: float  # prior of the matched mode in its cell (0 = no matching mode)
    distance_cells: int  # 0 on the route; k = inherited from a route cell k cells away
    route_theta: float = 0.0  # the route's own heading in (or, inherited, nearest to) the cell
    route_kappa: float = 0.0
    matched: bool = False  # a behavioural-map mode was found
    # accepted (class, θ): the goal-directed modes of this cell (on the route the route's own first);
    # empty for a near cell without any: the controller then compares with ``cls`` alone
    modes: tuple[tuple[str, float], ...] = ()

    def as_dict(self) -> dict[str, Any]:
        return {
            "ix": self.ix, "iy": self.iy, "cls": self.cls, "theta": round(self.theta, 6),
            "kappa": round(self.kappa, 6), "z": [round(v, 6) for v in self.z], "support": round(self.support, 6),
            "distance_cells": self.distance_cells, "route_theta": round(self.route_theta, 6),
            "route_kappa": round(self.route_kappa, 6), "matched": self.matched,
            "accepted": [{"cls": k, "theta": round(t, 6)} for k, t in self.modes],
        }


def _subsample_index(n: int, limit: int = MAX_ROUTE_POINTS) -> np.ndarray:
    if n <= limit:
        return np.arange(n)
    idx = np.unique(np.round(np.linspace(0, n - 1, limit)).astype(np.int64))
    return idx


@dataclass
class RouteReference:
    path: SampledPath
    cells: list[CellRef]
    start: tuple[float, float]
    goal: tuple[float, float]
    goal_name: str | None
    map_name: str
    map_hash: str
    bmap_id: str
    model_id: str
    origin_x: float
    origin_y: float
    cell_m: float
    nx: int
    ny: int
    danger_zones: list[list[list[float]]] = field(default_factory=list)
    timings_ms: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self._by_cell = {(c.ix, c.iy): c for c in self.cells}

    @property
    def route_cells(self) -> list[CellRef]:
        return [c for c in self.cells if c.distance_cells == 0]

    def reference_at(self, x: float, y: float) -> CellRef | None:
        """The reference of the cell containing (x, y), or None off the route's neighbourhood."""
        return self._by_cell.get(cell_index(x, y, self.origin_x, self.origin_y, self.cell_m))

    def to_json(self) -> dict[str, Any]:
        return {
            "map": self.map_name, "map_hash": self.map_hash, "bmap_id": self.bmap_id, "model_id": self.model_id,
            "start": list(self.start), "goal": list(self.goal), "goal_name": self.goal_name,
            "length_m": round(self.path.length, 3), "samples": len(self.path),
            "grid": {"origin_x": self.origin_x, "origin_y": self.origin_y, "cell_m": self.cell_m,
                     "nx": self.nx, "ny": self.ny},
            "route_cells": len(self.route_cells), "cells": [c.as_dict() for c in self.cells],
            "timings_ms": self.timings_ms,
        }

    def to_mission(self, mission_id: str, robot_id: str = "walker1") -> Any:
        """The :class:`shared.bus.messages.Mission` the controller consumes (route ≤ 2000 points)."""
        from shared.bus.messages import AcceptedMode, CellReference, Mission

        idx = _subsample_index(len(self.path))
        cells = [
            CellReference(
                ix=int(c.ix), iy=int(c.iy), cls=c.cls, theta_rad=float(c.theta),
                kappa_1pm=float(min(100.0, max(-100.0, c.kappa))), z=[float(v) for v in c.z],
                support=float(max(0.0, c.support)), distance_cells=int(c.distance_cells),
                accepted=[AcceptedMode(cls=k, theta_rad=float(t)) for k, t in c.modes],
            )
            for c in self.cells
            if c.ix >= 0 and c.iy >= 0
        ]
        return Mission(
            robot_id=robot_id,
            mission_id=mission_id,
            map_hash=self.map_hash,
            bmap_id=self.bmap_id,
            goal_x_m=float(self.goal[0]),
            goal_y_m=float(self.goal[1]),
            cell_m=float(self.cell_m),
            origin_x_m=float(self.origin_x),
            origin_y_m=float(self.origin_y),
            route_x_m=[float(v) for v in self.path.x[idx]],
            route_y_m=[float(v) for v in self.path.y[idx]],
            route_theta_rad=[float(v) for v in self.path.theta[idx]],
            route_kappa_1pm=[float(v) for v in self.path.kappa[idx]],
            cells=cells,
            danger_zones=[[[float(x), float(y)] for x, y in ring] for ring in self.danger_zones],
        )

    def to_geojson(self) -> dict[str, Any]:
        """A GeoJSON Feature: the route as a LineString (≤ 2000 points), references in properties."""
        idx = _subsample_index(len(self.path))
        props = self.to_json()
        props.pop("timings_ms", None)
        return {
            "type": "Feature",
            "geometry": {
                "type": "LineString",
                "coordinates": [[round(float(x), 4), round(float(y), 4)]
                                for x, y in zip(self.path.x[idx], self.path.y[idx], strict=False)],
            },
            "properties": props,
        }


# ---------------------------------------------------------------------- model cache
_MODELS: dict[str, Any] = {}
_IDS: weakref.WeakKeyDictionary[Any, str] = weakref.WeakKeyDictionary()
_LOCK = threading.Lock()


def _identity(model: Any) -> str:
    try:
        mid = _IDS.get(model)
    except TypeError:
        return model_identity(model)
    if mid is None:
        mid = model_identity(model)
        _IDS[model] = mid
    return mid


def model_for(bmap: BehaviouralMap, model: Any = None) -> Any:
    """The classifier to use with ``bmap``: ``model`` if given, else the model it was built
    with (``meta['model_name']``, loaded once per process). Refuses a different model."""
    if model is None:
        name = bmap.meta.get("model_name") or None
        key = f"{name}:{bmap.model_id}"
        with _LOCK:
            model = _MODELS.get(key)
        if model is None:
            from shared.behaviour.classifier import ClassifierError, load_model
            from shared.settings import get_settings

            try:
                model = load_model(name, threads=get_settings().classifier.torch_threads)
            except ClassifierError as exc:
                raise BehaviouralMapError(
                    f"behavioural map {bmap.bmap_id[:12]}… was built with model {name!r}, which cannot be "
                    f"loaded ({exc}); pass the model explicitly"
                ) from exc
            with _LOCK:
                _MODELS[key] = model
    mid = _identity(model)
    if mid != bmap.model_id:
        raise BehaviouralMapError(
            f"the model (id {mid[:12]}…) is not the one behavioural map {bmap.bmap_id[:12]}… was built with "
            f"(id {bmap.model_id[:12]}…, name {bmap.meta.get('model_name', '?')!r}); route classes would not "
            "match its modes: use that model or rebuild the behavioural map"
        )
    return model


# ---------------------------------------------------------------------- the query
def _extent(fmap: FloorMap) -> tuple[float, float, float, float]:
    x0, y0, x1, y1 = fmap.bounds
    if fmap.obstacles:
        a, b, c, d = fmap.obstacle_union.bounds
        x0, y0, x1, y1 = min(x0, a), min(y0, b), max(x1, c), max(y1, d)
    return x0, y0, x1, y1


def _check_point(fmap: FloorMap, p: Any, what: str) -> tuple[float, float]:
    """(x, y) in free space, or RouteError: "outside" beyond the map's extent (or its explicit
    boundary), "in_wall" inside the extent but not in free space."""
    try:
        x, y = (float(v) for v in p)
    except (TypeError, ValueError):
        raise RouteError("outside", f"{what} {p!r} is not an (x, y) pair of numbers") from None
    x0, y0, x1, y1 = _extent(fmap)
    outside = not (math.isfinite(x) and math.isfinite(y)) or not (x0 <= x <= x1 and y0 <= y <= y1)
    if not outside and fmap.boundary_explicit:
        outside = not shapely.intersects_xy(fmap.boundary_polygon, x, y)
    if outside:
        raise RouteError(
            "outside",
            f"{what} ({x:g}, {y:g}) is outside map {fmap.name!r} (x {x0:g}..{x1:g}, y {y0:g}..{y1:g} m); "
            "choose a point on the floor",
        )
    if not bool(fmap.contains(x, y)):
        raise RouteError(
            "in_wall",
            f"{what} ({x:g}, {y:g}) is inside a wall or obstacle of map {fmap.name!r}; choose a point in free space",
        )
    return x, y


def resolve_goal(fmap: FloorMap, goal: tuple[float, float] | str) -> tuple[tuple[float, float], str | None]:
    if isinstance(goal, str):
        try:
            p = fmap.place(goal)
        except MapError:
            known = ", ".join(p.name for p in fmap.places) or "none"
            raise RouteError(
                "unknown_place", f"map {fmap.name!r} has no place named {goal!r} (known places: {known})"
            ) from None
        return (p.x, p.y), goal
    return _check_point(fmap, goal, "destination"), None


def _with_accepted(cells: list[CellRef], flats: np.ndarray, bmap: BehaviouralMap, tol: float, min_prior: float,
                   route_theta: np.ndarray, goal_theta: np.ndarray) -> list[CellRef]:
    """Each cell (flat index ``flats``) with its accepted modes (module doc, step 5); per cell the
    route's heading there and the direction to the goal (NaN = none). All cells' modes are tested at once."""
    m, off = bmap.modes, bmap._offsets
    f0 = np.maximum(np.asarray(flats, np.int64), 0)
    lo, cnt = np.where(flats >= 0, off[f0], 0).astype(np.int64), np.where(flats >= 0, off[f0 + 1] - off[f0], 0)
    owner = np.repeat(np.arange(len(cells)), cnt)  # every mode of every cell, cell by cell, in the map's order
    idx = (np.arange(len(owner)) - np.repeat(np.cumsum(cnt) - cnt, cnt)) + np.repeat(lo, cnt)
    th, rth, gth = m["mode_theta"][idx], np.asarray(route_theta, float), np.asarray(goal_theta, float)
    near = (angle_diff(th, rth[owner]) <= tol) | (angle_diff(th, gth[owner]) <= tol)  # NaN direction: never near
    ok = (m["mode_prior"][idx] >= min_prior) & near
    sel = idx[ok]
    names, thetas = [CLASSES[int(k)] for k in m["mode_class"][sel]], [float(v) for v in m["mode_theta"][sel]]
    bounds = np.searchsorted(owner[ok], np.arange(len(cells) + 1))
    out = []
    for r, c in enumerate(cells):  # on the route, the route's own behaviour there first
        acc = [(c.cls, float(rth[r]))] if c.distance_cells == 0 else []
        acc += list(zip(names[bounds[r]:bounds[r + 1]], thetas[bounds[r]:bounds[r + 1]], strict=True))
        out.append(CellRef(c.ix, c.iy, c.cls, c.theta, c.kappa, c.z, c.support, c.distance_cells, c.route_theta,
                           c.route_kappa, c.matched, tuple(acc[:16])))
    return out


def _cell_points(cells: list[CellRef], flats: np.ndarray, sample_cell: np.ndarray, path: SampledPath,
                 grid: Any) -> np.ndarray:
    """Where each cell (flat index ``flats``) is judged from: the mean of its route samples (route
    cells; ``sample_cell`` = the cell of each path sample), else its centre."""
    ix = np.array([c.ix for c in cells], np.int64)
    iy = np.array([c.iy for c in cells], np.int64)
    pts = np.column_stack([grid.origin_x + (ix + 0.5) * grid.cell_m, grid.origin_y + (iy + 0.5) * grid.cell_m])
    ok = sample_cell >= 0
    n = max(grid.n_cells, 1)
    cnt = np.bincount(sample_cell[ok], minlength=n).astype(float)
    sx = np.bincount(sample_cell[ok], weights=path.x[ok], minlength=n)
    sy = np.bincount(sample_cell[ok], weights=path.y[ok], minlength=n)
    on = np.array([c.distance_cells == 0 for c in cells]) & (flats >= 0)
    on[on] &= cnt[flats[on]] > 0
    pts[on, 0] = sx[flats[on]] / cnt[flats[on]]
    pts[on, 1] = sy[flats[on]] / cnt[flats[on]]
    return pts


def _goal_headings(fmap: FloorMap, goal: tuple[float, float], pts: np.ndarray) -> np.ndarray:
    """The direction to the goal along the roadmap from each point; NaN where there is none."""
    from shared.planning.paths import get_prm
    from shared.planning.prm import PRMError

    if not len(pts):
        return np.zeros(0)
    try:
        return get_prm(fmap).goal_headings(goal, pts)
    except PRMError:
        return np.full(len(pts), np.nan)


def route_reference(
    bmap: BehaviouralMap,
    fmap: FloorMap,
    start: tuple[float, float],
    goal: tuple[float, float] | str,
    *,
    model: Any = None,
    theta0: float | None = None,
) -> RouteReference:
    """Reference of the route from ``start`` to ``goal`` (point or place name); see module doc."""
    import time

    from shared.planning.paths import PathError, plan_path
    from shared.settings import get_settings

    t0 = time.perf_counter()
    cfg = get_settings().bmap
    goal_xy, goal_name = resolve_goal(fmap, goal)
    start_xy = _check_point(fmap, start, "start")
    model = model_for(bmap, model)
    t1 = time.perf_counter()
    try:
        path = plan_path(fmap, start_xy, goal_xy, theta0=theta0)
    except (PathError, ValueError) as exc:
        dest = f"place {goal_name!r}" if goal_name else f"({goal_xy[0]:g}, {goal_xy[1]:g})"
        raise RouteError(
            "unreachable",
            f"no walkable route from ({start_xy[0]:g}, {start_xy[1]:g}) to {dest} on map {fmap.name!r}: {exc}",
        ) from exc
    t2 = time.perf_counter()
    grid = bmap.grid
    n = int(getattr(model, "n", bmap.meta.get("window_n", 12)))
    windows, wcell, _, _ = path_windows_in_cells(path, grid, n, 1)
    if len(windows):
        probs, lat = model.classify(windows)
        probs = np.asarray(probs, float)
        lat = np.asarray(lat, float).reshape(len(windows), -1)
    else:
        probs = np.zeros((0, 3))
        lat = np.zeros((0, bmap.latent))
    t3 = time.perf_counter()

    sample_cell = grid.flat_index(path.x, path.y)
    # the longest visit (run of consecutive samples) of each cell, in the order the route enters it
    change = np.flatnonzero(np.diff(sample_cell)) + 1
    run_start = np.concatenate([[0], change]).astype(np.int64)
    run_len = np.diff(np.concatenate([run_start, [len(sample_cell)]]))
    run_cell = sample_cell[run_start]
    ok = run_cell >= 0
    run_start, run_len, run_cell = run_start[ok], run_len[ok], run_cell[ok]
    by_len = np.lexsort((run_start, -run_len, run_cell))  # per cell: longest run first
    first_of_cell = np.ones(len(by_len), bool)
    first_of_cell[1:] = run_cell[by_len][1:] != run_cell[by_len][:-1]
    longest = by_len[first_of_cell]
    _, first_seen = np.unique(run_cell, return_index=True)
    entry = {int(c): k for k, c in enumerate(run_cell[np.sort(first_seen)])}
    longest = longest[np.argsort([entry[int(c)] for c in run_cell[longest]])]
    cells = run_cell[longest]
    a0, ln = run_start[longest], run_len[longest]
    # route heading (circular mean) and mean curvature over each longest visit (cumulative sums)
    def visit_sum(v: np.ndarray) -> np.ndarray:
        cs = np.concatenate([[0.0], np.cumsum(v)])
        return cs[a0 + ln] - cs[a0]

    route_th = np.arctan2(visit_sum(np.sin(path.theta)), visit_sum(np.cos(path.theta)))
    route_ka = visit_sum(path.kappa) / ln
    # mean class probabilities and latent of the windows ending in each cell
    sorter = np.argsort(cells)
    k_of_window = np.full(len(wcell), -1, np.int64)
    if len(wcell) and len(cells):
        j = np.searchsorted(cells[sorter], wcell)
        j = np.minimum(j, len(cells) - 1)
        hit = cells[sorter][j] == wcell
        k_of_window[hit] = sorter[j[hit]]
    sel = k_of_window >= 0
    psum = np.zeros((len(cells), 3))
    zsum = np.zeros((len(cells), lat.shape[1] if lat.ndim == 2 else bmap.latent))
    nwin = np.bincount(k_of_window[sel], minlength=len(cells)).astype(float)
    if sel.any():
        np.add.at(psum, k_of_window[sel], probs[sel])
        np.add.at(zsum, k_of_window[sel], lat[sel])
    first_probs = probs[0] if len(probs) else np.array([0.0, 0.0, 1.0])
    first_lat = lat[0] if len(lat) else np.zeros(zsum.shape[1])
    have = nwin > 0
    pmean = np.where(have[:, None], psum / np.maximum(nwin, 1)[:, None], first_probs[None, :])
    zmean = np.where(have[:, None], zsum / np.maximum(nwin, 1)[:, None], first_lat[None, :])
    cls_k = pmean.argmax(axis=1)
    tol = cfg.match_tolerance_rad
    m = bmap.modes
    off = bmap._offsets
    ixs, iys = grid.unflat(cells)
    refs: list[CellRef] = []
    for r in range(len(cells)):
        cell, k, rth, rka = int(cells[r]), int(cls_k[r]), float(route_th[r]), float(route_ka[r])
        lo, hi = int(off[cell]), int(off[cell + 1])
        ref = None
        if hi > lo:
            same = np.flatnonzero(m["mode_class"][lo:hi] == k) + lo
            if len(same):
                d = angle_diff(m["mode_theta"][same], rth)
                j = int(np.argmin(d))
                if d[j] <= tol:
                    i = int(same[j])
                    ref = CellRef(int(ixs[r]), int(iys[r]), CLASSES[k], float(m["mode_theta"][i]),
                                  float(m["mode_kappa"][i]), tuple(m["mode_z"][i].tolist()),
                                  float(m["mode_prior"][i]), 0, rth, rka, True)
        if ref is None:
            ref = CellRef(int(ixs[r]), int(iys[r]), CLASSES[k], rth, rka, tuple(zmean[r].tolist()), 0.0, 0,
                          rth, rka, False)
        refs.append(ref)
    # neighbours of the route inherit the nearest route cell's reference
    radius = int(cfg.near_route_cells)
    near: list[CellRef] = []
    if radius > 0 and refs:
        d = np.arange(-radius, radius + 1)
        dx, dy = (v.ravel() for v in np.meshgrid(d, d))
        cx = (ixs[:, None] + dx[None, :]).ravel()
        cy = (iys[:, None] + dy[None, :]).ravel()
        cand = np.unique(grid.flat(cx, cy))
        cand = cand[cand >= 0]
        cand = cand[grid.valid[cand] & ~np.isin(cand, cells)]
        if len(cand):
            qx, qy = grid.unflat(cand)
            # nearest route cell by centre distance (ties: the earlier route cell)
            d2 = (qx[:, None] - ixs[None, :]) ** 2 + (qy[:, None] - iys[None, :]) ** 2
            j = d2.argmin(axis=1)
            dist = np.maximum(np.abs(qx - ixs[j]), np.abs(qy - iys[j]))
            order = np.lexsort((qx, qy, dist))
            for q in order:
                src = refs[int(j[q])]
                near.append(CellRef(int(qx[q]), int(qy[q]), src.cls, src.theta, src.kappa, src.z, src.support,
                                    int(dist[q]), src.route_theta, src.route_kappa, src.matched))
    cells_out = refs + near
    flats = grid.flat(np.array([c.ix for c in cells_out], np.int64), np.array([c.iy for c in cells_out], np.int64))
    pts = _cell_points(cells_out, flats, sample_cell, path, grid)
    goal_theta = _goal_headings(fmap, goal_xy, pts)
    # the route's heading: its mean over the cell on the route, at the nearest route sample off it
    nearest = cKDTree(np.column_stack([path.x, path.y])).query(pts)[1]
    route_theta = np.array([c.route_theta if c.distance_cells == 0 else float(path.theta[i])
                            for c, i in zip(cells_out, nearest, strict=True)])  # fmt: skip
    cells_out = _with_accepted(cells_out, flats, bmap, cfg.accept_tolerance_rad, cfg.accept_min_prior, route_theta,
                               goal_theta)  # fmt: skip
    t4 = time.perf_counter()
    return RouteReference(
        path=path, cells=cells_out, start=start_xy, goal=(float(goal_xy[0]), float(goal_xy[1])),
        goal_name=goal_name, map_name=fmap.name, map_hash=fmap.content_hash(), bmap_id=bmap.bmap_id,
        model_id=bmap.model_id, origin_x=grid.origin_x, origin_y=grid.origin_y, cell_m=grid.cell_m,
        nx=grid.nx, ny=grid.ny,
        danger_zones=[[[float(x), float(y)] for x, y in d.ring] for d in fmap.danger_zones],
        timings_ms={"checks": round((t1 - t0) * 1e3, 3), "plan": round((t2 - t1) * 1e3, 3),
                    "classify": round((t3 - t2) * 1e3, 3), "match": round((t4 - t3) * 1e3, 3)},
    )
