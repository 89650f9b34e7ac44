"""Synthetic human-like paths: roadmap shortest paths smoothed into G2 clothoid splines.

* :func:`plan_path` — one path (start → goal) on a cached roadmap; used online for the
  route reference (made in :mod:`shared.planning.plan`, found here too).
* :func:`generate_random_paths` — random start/goal pairs in free space at least
  ``paths.min_pair_distance_m`` apart (optionally drawn from named places / areas); label -1.
* :func:`generate_cross_paths` — the paper's cross-intersection protocol: paths from the
  end of one arm of a cross to the end of the left / right / opposite arm, in equal thirds,
  labelled with an index into ``CLASSES = ("left", "right", "straight")``; optionally the
  whole protocol is rotated by 0/90/180/270° about the map centre.

Generation uses every core: ``workers`` processes = the calling process plus a process
pool of workers - 1: ``fork`` when the process has neither zenoh nor torch loaded (the
children inherit the roadmap), otherwise ``spawn`` (``paths.start_method``). Each pool worker rebuilds the roadmap from
(map, parameters, seed) in its initializer; the parent generates chunks of path indices
itself while the pool starts and keeps it fed. Path i draws its random numbers from ``default_rng([seed, i, attempt])``,
so the result is the same for any number of workers. A path that cannot be planned or
repaired is dropped and counted in :class:`GenerationStats` (and retried with the next
attempt number), never returned.
"""

from __future__ import annotations

import math
import os
import time
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np
import shapely
import shapely.affinity
from shapely.geometry import Point, Polygon, box

from shared.maps.model import FloorMap
from shared.planning.fitting import FitRequest, FitStats
from shared.planning.plan import PathError as PathError  # (re-exported: where generation's callers find it)
from shared.planning.plan import fit_routes, plan_on_roadmap, roadmap_params
from shared.planning.plan import get_prm as get_prm
from shared.planning.plan import plan_path as plan_path
from shared.planning.prm import PRM, PRMError
from shared.planning.sampling import CLASSES, LABEL_UNKNOWN, PathSet, SampledPath

_MAX_ATTEMPTS = 25


@dataclass
class GenerationStats:
    generated: int = 0
    dropped: int = 0
    reasons: dict[str, int] = field(default_factory=dict)
    seconds: float = 0.0  # wall clock of the whole generation (roadmap, pool start-up, paths)
    startup_s: float = 0.0  # until the first pool result (the parent generates meanwhile)
    cpu_s: float = 0.0  # process CPU time spent generating paths, summed over processes
    workers: int = 1
    failed: int = 0  # path indices given up after every attempt (random pairs only)
    max_kappa_jump: float = 0.0  # max |κ jump| at spline nodes over every returned path (1/m)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_meta(cls, meta: dict[str, Any]) -> GenerationStats:
        return cls(**meta.get("stats", {}))


# ---------------------------------------------------------------------- protocols
@dataclass(frozen=True)
class CrossLayout:
    """Geometry of a cross map: centre, arm corridor [lo, hi] (lateral) and arm end regions."""

    cx: float
    cy: float
    lo: float  # lateral corridor bounds of the south arm (x)
    hi: float
    y_min: float  # south edge of the map
    end_depth: float  # the end region spans this many metres from the arm's end
    lateral_margin: float

    def region(self, arm: str, rotation_deg: int) -> Polygon:
        """End region of arm (south/east/north/west of the unrotated protocol), rotated."""
        return _region(self, arm, int(rotation_deg) % 360)

    def _make_region(self, arm: str, rotation_deg: int) -> Polygon:
        ry0 = self.y_min + 0.5
        ry1 = self.y_min + self.end_depth
        south = box(self.lo + self.lateral_margin, ry0, self.hi - self.lateral_margin, ry1)
        turns = {"south": 0, "east": 90, "north": 180, "west": 270}[arm] + rotation_deg
        return shapely.affinity.rotate(south, turns, origin=(self.cx, self.cy))


@lru_cache(maxsize=256)
def _region(layout: CrossLayout, arm: str, rotation_deg: int) -> Polygon:
    return layout._make_region(arm, rotation_deg)


def cross_layout(fmap: FloorMap, *, end_depth: float = 3.0, lateral_margin: float = 0.5) -> CrossLayout:
    """Detect the south arm of a cross map (corridor through the bottom edge at the centre)."""
    x0, y0, x1, y1 = fmap.bounds
    cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    probe = shapely.LineString([(x0 - 1, y0 + 1.0), (x1 + 1, y0 + 1.0)]).intersection(fmap.free_space)
    pieces = list(getattr(probe, "geoms", [probe]))
    lo = hi = None
    for g in pieces:
        if g.is_empty:
            continue
        a, _, b, _ = g.bounds
        if a - 1e-9 <= cx <= b + 1e-9:
            lo, hi = a, b
    if lo is None or hi is None or hi - lo < 2 * lateral_margin + 0.5:
        raise PathError(
            f"map {fmap.name!r} is not a cross: no corridor through the centre x={cx:.2f} at its bottom edge"
        )
    lay = CrossLayout(cx, cy, float(lo), float(hi), float(y0), end_depth, lateral_margin)
    for arm in ("south", "east", "north", "west"):
        r = lay.region(arm, 0)
        if not fmap.free_space.contains(r):
            raise PathError(f"map {fmap.name!r} is not a symmetric cross: the {arm} arm end is not free")
    return lay


# arm reached from the south arm for each class
_GOAL_ARM = {0: "west", 1: "east", 2: "north"}  # left, right, straight
_EXPECTED_TURN = {0: math.pi / 2, 1: -math.pi / 2, 2: 0.0}


@lru_cache(maxsize=1024)
def _box_bounds(poly: Polygon) -> tuple[float, float, float, float, bool, np.ndarray, np.ndarray]:
    x0, y0, x1, y1 = poly.bounds
    lo = np.array([x0, y0])
    return x0, y0, x1, y1, abs(poly.area - (x1 - x0) * (y1 - y0)) < 1e-9, lo, np.array([x1, y1]) - lo


def _uniform_in(poly: Polygon, rng: np.random.Generator) -> np.ndarray:
    x0, y0, x1, y1, is_box, lo, span = _box_bounds(poly)
    if is_box:  # axis-aligned box (cross end regions): rng.uniform(lo, hi) without its broadcasting cost
        return lo + span * rng.random(2)
    for _ in range(1000):
        p = rng.uniform((x0, y0), (x1, y1))
        if poly.contains(Point(p)):
            return p
    raise PathError("cannot sample inside a region")  # pragma: no cover


@dataclass(frozen=True)
class _Job:
    protocol: str  # "random" | "cross"
    seed: int
    count: int
    min_dist: float
    rotations: tuple[int, ...] = (0,)
    layout: CrossLayout | None = None
    areas: tuple[Any, ...] = ()
    turn_tolerance: float = math.radians(45)


def _areas(fmap: FloorMap, areas: Iterable[Any] | None) -> tuple[Any, ...]:
    out = []
    for a in areas or ():
        if isinstance(a, str):
            p = fmap.place(a)
            out.append(Point(p.x, p.y).buffer(1.0))
        elif isinstance(a, Polygon):
            out.append(a)
        else:
            out.append(Polygon(a))
    if out and len(out) < 2:
        raise PathError("pairs drawn from areas need at least two areas / places")
    return tuple(out)


def _draw(prm: PRM, job: _Job, i: int, attempt: int) -> tuple[np.random.Generator, int, float | None, Any, Any] | None:
    """Attempt ``attempt`` of path ``i``: its generator (the fit draws from it next), label, expected turn, start and
    goal; None when no pair far enough apart was found. Raises PRMError (a place with no free point)."""
    rng = np.random.default_rng([job.seed, i, attempt])
    if job.protocol == "cross":
        assert job.layout is not None
        label = i % 3
        rot = job.rotations[(i // 3) % len(job.rotations)]
        start = _uniform_in(job.layout.region("south", rot), rng)
        goal = _uniform_in(job.layout.region(_GOAL_ARM[label], rot), rng)
        return rng, label, _EXPECTED_TURN[label], start, goal
    if job.areas:
        ia, ib = rng.choice(len(job.areas), size=2, replace=False)
        start = prm.random_free_points(1, rng, region=job.areas[ia])[0]
        goal = prm.random_free_points(1, rng, region=job.areas[ib])[0]
        return rng, LABEL_UNKNOWN, None, start, goal
    for _ in range(100):
        start, goal = prm.random_free_points(2, rng)
        if np.hypot(*(goal - start)) >= job.min_dist:
            return rng, LABEL_UNKNOWN, None, start, goal
    return None


def _first_attempts(prm: PRM, job: _Job, indices: Sequence[int]) -> dict[int, tuple[Any, Any, Any]]:
    """Attempt 0 of each path of a chunk drawn, all its pairs routed in one :meth:`PRM.shortest_paths` call and all
    its routes fitted in one :func:`fit_routes` call: per index (what :func:`_draw` gave or raised, the route or the
    PRMError routing it raised, (path or None, its FitStats); None where not routed / not fitted)."""
    drawn: dict[int, Any] = {}
    for i in indices:
        try:
            drawn[i] = _draw(prm, job, i, 0)
        except PRMError as exc:
            drawn[i] = exc
    ok = [i for i in indices if isinstance(drawn[i], tuple)]
    routes = dict(zip(ok, prm.shortest_paths([drawn[i][3] for i in ok], [drawn[i][4] for i in ok]), strict=True)) if ok else {}
    routed = [i for i in ok if not isinstance(routes[i], PRMError)]
    reqs = [FitRequest(routes[i], rng=drawn[i][0]) for i in routed]
    fitted = {i: (path, r.stats) for i, r, path in zip(routed, reqs, fit_routes(prm, reqs), strict=True)}
    return {i: (drawn[i], routes.get(i), fitted.get(i)) for i in indices}


def _one_path(prm: PRM, job: _Job, i: int,
              first: tuple[Any, Any, Any] | None = None) -> tuple[SampledPath | None, int, Counter, float]:
    """Path ``i``: up to _MAX_ATTEMPTS draws until one is routed, fitted and (cross) turns as its label says.
    ``first``: attempt 0 already drawn, routed and fitted (:func:`_first_attempts`)."""
    reasons: Counter = Counter()
    for attempt in range(_MAX_ATTEMPTS):
        label = LABEL_UNKNOWN
        try:
            d, route, fitted = first if attempt == 0 and first is not None else (_draw(prm, job, i, attempt), None, None)
            if isinstance(d, PRMError):
                raise d
            if d is None:
                reasons["pair_too_close"] += 1
                continue
            rng, label, expected, start, goal = d
            if isinstance(route, PRMError):
                raise route
            if fitted is not None:
                path, st = fitted
            else:
                st = FitStats()
                path = plan_on_roadmap(prm, start, goal, None, None, st, rng, route=route)
        except PRMError as exc:
            msg = str(exc)
            key = "different_components" if "components" in msg else "unreachable" if "cannot see" in msg else "prm"
            reasons[key] += 1
            continue
        if path is None:
            reasons[st.reason or "unrepairable"] += 1
            continue
        if expected is not None:
            turn = path.theta[-1] - path.theta[0]
            if abs(turn - expected) > job.turn_tolerance:
                reasons["wrong_turn"] += 1
                continue
        return path, label, reasons, st.kappa_jump
    return None, LABEL_UNKNOWN, reasons, 0.0


# ---------------------------------------------------------------------- process pool
_W: dict[str, Any] = {}


def _init_worker(fmap: FloorMap, seed: int, params: dict[str, Any], job: _Job) -> None:
    from shared.planning.free_space import free_space_checker
    from shared.settings import get_settings

    prm = get_prm(fmap, seed, **params)
    prm.prepare_queries()  # in the parent before a fork pool starts: the children inherit it
    cfg = get_settings().paths
    for c in (cfg.check_margin_m, cfg.shortcut_clearance_m):
        free_space_checker(fmap, c)
    _W["prm"] = prm
    _W["job"] = job


def _run_chunk(
    indices: Sequence[int],
) -> tuple[list[tuple[int, tuple[np.ndarray, ...] | None, int, dict[str, int], float]], float]:
    prm, job = _W["prm"], _W["job"]
    c0 = time.process_time()
    out = []
    first = _first_attempts(prm, job, indices)
    for i in indices:
        path, label, reasons, jump = _one_path(prm, job, i, first[i])
        arrs = None if path is None else (path.s, path.x, path.y, path.theta, path.kappa)
        out.append((i, arrs, label, dict(reasons), jump))
    return out, time.process_time() - c0


def _generate(fmap: FloorMap, job: _Job, *, workers: int | None, progress: bool,
              prm_params: dict[str, Any] | None, meta_extra: dict[str, Any]) -> PathSet:
    t0 = time.perf_counter()
    params = roadmap_params(prm_params)
    if workers is None:
        workers = os.cpu_count() or 1
    workers = max(1, min(int(workers), max(1, job.count // 16)))
    n = job.count
    chunk = max(4, min(32, math.ceil(n / (workers * 8))))
    chunks = [list(range(a, min(n, a + chunk))) for a in range(0, n, chunk)]
    results: list[Any] = []
    bar = None
    if progress:
        import sys

        from tqdm import tqdm

        bar = tqdm(total=n, unit="path", file=sys.stderr, disable=not sys.stderr.isatty())

    cpu = [0.0]

    def done(rc: tuple[list[Any], float]) -> None:
        r, c = rc
        results.extend(r)
        cpu[0] += c
        if bar is not None:
            bar.update(len(r))

    startup = 0.0
    if workers == 1:
        _init_worker(fmap, job.seed, params, job)
        startup = time.perf_counter() - t0
        for c in chunks:
            done(_run_chunk(c))
    else:
        # workers - 1 spawned processes plus this one: the parent generates paths while the
        # pool starts (a spawn worker needs ~0.5-1 s to import and build its roadmap) and
        # keeps feeding the pool two chunks per process ahead.
        import multiprocessing as mp
        from collections import deque

        method = _start_method()
        ctx = mp.get_context(method)
        if method == "fork":  # children inherit the roadmap built here: no start-up cost
            _init_worker(fmap, job.seed, params, job)
        pending = deque(chunks)
        with ctx.Pool(workers - 1, initializer=_init_worker, initargs=(fmap, job.seed, params, job)) as pool:
            inflight: list[Any] = []
            for _ in range(min(len(pending), 2 * (workers - 1))):
                inflight.append(pool.apply_async(_run_chunk, (pending.pop(),)))
            _init_worker(fmap, job.seed, params, job)
            first_remote = None
            while pending or inflight:
                for f in [f for f in inflight if f.ready()]:
                    inflight.remove(f)
                    done(f.get())
                    if first_remote is None:
                        first_remote = time.perf_counter() - t0
                    if pending:
                        inflight.append(pool.apply_async(_run_chunk, (pending.pop(),)))
                if pending:
                    done(_run_chunk(pending.popleft()))
                elif inflight:
                    inflight[0].wait(0.005)
            startup = first_remote if first_remote is not None else time.perf_counter() - t0
    if bar is not None:
        bar.close()
    results.sort(key=lambda r: r[0])
    paths: list[SampledPath] = []
    labels: list[int] = []
    reasons: Counter = Counter()
    failed = []
    max_jump = 0.0
    for i, arrs, label, rs, jump in results:
        reasons.update(rs)
        max_jump = max(max_jump, jump)
        if arrs is None:
            failed.append(i)
            continue
        paths.append(SampledPath(*arrs))
        labels.append(label)
    if failed and (job.protocol == "cross" or not paths):
        raise PathError(
            f"{len(failed)} of {n} paths could not be generated in {_MAX_ATTEMPTS} attempts each "
            f"(first index {failed[0]}; reasons {dict(reasons)})"
        )
    stats = GenerationStats(
        generated=len(paths), dropped=int(sum(reasons.values())), reasons=dict(reasons),
        seconds=time.perf_counter() - t0, startup_s=startup, cpu_s=cpu[0], workers=workers, failed=len(failed),
        max_kappa_jump=max_jump,
    )
    from shared.settings import get_settings

    meta = {
        "generator": "shared.planning.paths",
        "protocol": job.protocol,
        "seed": job.seed,
        "count": n,
        "map_name": fmap.name,
        "map_hash": fmap.content_hash(),
        "prm": params,
        "paths": get_settings().paths.model_dump(),
        "stats": stats.as_dict(),
        **meta_extra,
    }
    return PathSet(paths=paths, labels=np.asarray(labels, dtype=np.int64), meta=meta)


def _start_method() -> str:
    """``fork`` only where it is safe: Linux, and no zenoh session library or torch thread pool
    loaded in this process (never fork after a session is open); ``spawn`` otherwise."""
    import sys

    from shared.settings import get_settings

    pref = get_settings().paths.start_method
    if pref != "auto":
        return pref
    if sys.platform.startswith("linux") and not ({"zenoh", "torch"} & set(sys.modules)):
        return "fork"
    return "spawn"


def generate_random_paths(
    fmap: FloorMap,
    count: int,
    seed: int = 0,
    *,
    areas: Iterable[Any] | None = None,
    min_distance: float | None = None,
    workers: int | None = None,
    progress: bool = False,
    prm_params: dict[str, Any] | None = None,
) -> PathSet:
    """``count`` paths between random free points (or between random ``areas``: place names,
    shapely polygons or rings), start/goal at least ``min_distance`` apart; labels -1."""
    from shared.settings import get_settings

    if count < 0:
        raise PathError(f"count must be ≥ 0, got {count}")
    md = get_settings().paths.min_pair_distance_m if min_distance is None else float(min_distance)
    job = _Job(protocol="random", seed=int(seed), count=int(count), min_dist=md, areas=_areas(fmap, areas))
    return _generate(fmap, job, workers=workers, progress=progress, prm_params=prm_params,
                     meta_extra={"min_pair_distance_m": md, "areas": len(job.areas)})


def generate_cross_paths(
    fmap: FloorMap,
    count: int | None = None,
    seed: int = 0,
    *,
    rotations: Sequence[int] = (0,),
    workers: int | None = None,
    progress: bool = False,
    prm_params: dict[str, Any] | None = None,
) -> PathSet:
    """The cross-intersection protocol: path i has class i % 3 (left, right, straight) and
    rotation ``rotations[(i // 3) % len(rotations)]``; starts and goals are uniform in the
    last 3 m of the arms, 0.5 m off the corridor walls. Default count: paths.cross_paths."""
    from shared.settings import get_settings

    count = get_settings().paths.cross_paths if count is None else int(count)
    rots = tuple(int(r) % 360 for r in rotations)
    if not rots or any(r % 90 for r in rots):
        raise PathError(f"rotations must be multiples of 90 degrees, got {tuple(rotations)}")
    lay = cross_layout(fmap)
    job = _Job(protocol="cross", seed=int(seed), count=count, min_dist=0.0, rotations=rots, layout=lay)
    return _generate(fmap, job, workers=workers, progress=progress, prm_params=prm_params,
                     meta_extra={"rotations": list(rots), "classes": list(CLASSES)})
