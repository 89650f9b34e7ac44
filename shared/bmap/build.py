"""Build a behavioural map (:func:`build_behavioural_map`): per grid cell, the behaviour modes of
people walking through it.

1. The grid and its reachable cells (:mod:`shared.bmap.coverage`).
2. Synthetic paths in rounds. Round 0: random start/goal pairs over the whole floor
   (:func:`shared.planning.paths.generate_random_paths`, every core), plus pairs between named
   places if the map has two or more; sized for ``mean_windows_per_cell`` windows per
   reachable cell on small maps (on large maps at most 200 paths beyond twice the coverage
   target); then the same numbers of random and place pairs again on a roadmap of each of
   ``population_clearances_m`` (own seeds): the population also holds people who keep further
   from walls, with wider turns (not in the paper, whose paths all come from one roadmap).
   Each later round aims short paths (:func:`shared.planning.paths.plan_path`, the same
   roadmap + G2 spline, in a process pool when worth it) at the reachable cells that still
   have fewer than ``min_samples_per_cell`` windows (at most one per 3 × 3 block per round:
   a path ending in a cell also crosses its neighbours): goal inside the cell, start in a
   reachable cell 1.5–5 cells away; 1, 2, 4, … paths per cell per round, sized by what
   earlier aimed paths really left there. Rounds stop when every reachable cell is covered
   or at ``max_rounds`` / ``max_paths``; an uncovered cell that smooth paths (almost) never
   end in (at least 4 aimed paths failed, 3 in 4 or more) is reported in
   ``coverage['unplannable_cells']`` and no longer counted as reachable.
3. Every window classified and assigned to a cell (:mod:`shared.bmap.records`).
4. Per cell and class, the directions clustered into behaviour modes (:mod:`shared.bmap.modes`);
   the result is a :class:`shared.bmap.artefact.BehaviouralMap`.
"""

from __future__ import annotations

import math
import time
from typing import Any, Protocol

import numpy as np

from shared.bmap.artefact import BehaviouralMap, BehaviouralMapError, model_identity, model_name
from shared.bmap.coverage import aimed_pairs, reachability, thin_targets
from shared.bmap.grid import SquareGrid
from shared.bmap.modes import cluster_modes
from shared.bmap.records import WindowRecords, classify_paths, progress_bar
from shared.maps.model import FloorMap
from shared.planning.sampling import PathSet, SampledPath

__all__ = ["WindowModel", "build_behavioural_map"]


class WindowModel(Protocol):
    """What the build needs from a classifier (see :mod:`shared.behaviour.classifier`)."""

    n: int

    def classify(self, windows: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...


# process pool for aimed paths (spawn; each worker rebuilds the same cached roadmap)
_AIM: dict[str, Any] = {}


def _aim_init(fmap: FloorMap) -> None:
    from shared.planning.paths import get_prm

    _AIM["prm"] = get_prm(fmap)


def _aim_plan(pairs: np.ndarray) -> list[tuple[np.ndarray, ...] | None]:
    from shared.planning.paths import PathError, plan_path

    out: list[tuple[np.ndarray, ...] | None] = []
    for sx, sy, gx, gy in pairs:
        try:
            p = plan_path(_AIM["prm"], (sx, sy), (gx, gy))
        except (PathError, ValueError):
            out.append(None)
            continue
        out.append((p.s, p.x, p.y, p.theta, p.kappa))
    return out


class _AimedPlanner:
    """Plans (start, goal) pairs with :func:`shared.planning.paths.plan_path`, in-process or in a pool
    created once per build when a round is long enough to pay for it."""

    def __init__(self, fmap: FloorMap, prm: Any, workers: int | None, progress: bool) -> None:
        import os

        self.fmap, self.prm, self.progress = fmap, prm, progress
        self.workers = max(1, int(workers if workers is not None else (os.cpu_count() or 1)))
        self.pool: Any = None
        self.per_path = 0.01
        self.failed = 0

    def plan(self, pairs: np.ndarray) -> list[SampledPath | None]:
        """One path per (sx, sy, gx, gy) row; None where plan_path found none."""
        t0 = time.perf_counter()
        bar = progress_bar(self.progress, len(pairs), "aimed paths", "path")
        results: list[Any] = []
        if self.workers > 1 and self.pool is None and len(pairs) * self.per_path > 4.0:
            import multiprocessing as mp

            self.pool = mp.get_context("spawn").Pool(self.workers, initializer=_aim_init, initargs=(self.fmap,))
        if self.pool is not None:
            size = max(4, min(64, math.ceil(len(pairs) / (self.workers * 8))))
            chunks = [pairs[i : i + size] for i in range(0, len(pairs), size)]
            for r in self.pool.imap(_aim_plan, chunks):
                results.extend(r)
                if bar is not None:
                    bar.update(len(r))
        else:
            _AIM["prm"] = self.prm
            for i in range(0, len(pairs), 16):
                r = _aim_plan(pairs[i : i + 16])
                results.extend(r)
                if bar is not None:
                    bar.update(len(r))
            self.per_path = max(1e-4, (time.perf_counter() - t0) / max(1, len(pairs)))
        if bar is not None:
            bar.close()
        self.failed += sum(r is None for r in results)
        return [None if r is None else SampledPath(*r) for r in results]

    def close(self) -> None:
        if self.pool is not None:
            self.pool.close()
            self.pool.join()
            self.pool = None


def build_behavioural_map(
    fmap: FloorMap,
    model: Any,
    *,
    paths: PathSet | None = None,
    seed: int = 0,
    workers: int | None = None,
    progress: bool = False,
    cell_m: float | None = None,
    min_samples: int | None = None,
    max_paths: int | None = None,
    max_rounds: int | None = None,
    map_source: str | None = None,
) -> BehaviouralMap:
    """Build the behavioural map of ``fmap`` with classifier ``model`` (see module doc).

    ``paths``: use exactly these paths (no coverage rounds). ``workers``: processes for path
    generation (None = every core when a round is long enough to pay for a process pool).
    """
    from shared.planning.paths import PathError, generate_random_paths, get_prm
    from shared.planning.prm import PRMError
    from shared.settings import get_settings

    cfg = get_settings().bmap
    ds = get_settings().paths.sample_ds_m
    t0 = time.perf_counter()
    mid = model_identity(model)
    min_samples = cfg.min_samples_per_cell if min_samples is None else int(min_samples)
    max_paths = cfg.max_paths if max_paths is None else int(max_paths)
    max_rounds = cfg.max_rounds if max_rounds is None else int(max_rounds)
    grid = SquareGrid.from_map(fmap, cell_m=cell_m)
    prm = get_prm(fmap)
    reach = reachability(grid, prm, min_fraction=cfg.reachable_min_fraction, seed=seed)
    reachable = reach.reachable
    stride = cfg.window_stride
    parts: list[WindowRecords] = []
    counts = np.zeros(grid.n_cells, np.int64)
    rounds: list[dict[str, Any]] = []
    unplannable: list[int] = []
    n_paths = 0
    t_paths = t_cls = 0.0

    def absorb(ps: list[SampledPath], kind: str, seconds: float) -> None:
        nonlocal n_paths, t_cls, t_paths
        tc = time.perf_counter()
        rec = classify_paths(ps, grid, model, stride=stride, progress=progress, counts=counts,
                             cap=cfg.max_windows_per_cell)
        t_cls += time.perf_counter() - tc
        t_paths += seconds
        parts.append(rec)
        n_paths += len(ps)
        rounds.append({"kind": kind, "paths": len(ps), "windows": int(len(rec.cell)),
                       "covered": int(np.sum(counts[reachable] >= min_samples)), "paths_s": round(seconds, 3)})

    planner = _AimedPlanner(fmap, prm, workers, progress)
    try:
        if paths is not None:
            absorb(paths.paths, "given", 0.0)
        else:
            n_reach = int(reachable.sum())
            if n_reach == 0:
                raise BehaviouralMapError(
                    f"map {fmap.name!r}: no cell is reachable by paths (free space too narrow for the roadmap "
                    f"clearance settings.prm.clearance_m = {prm.clearance}?)"
                )
            # round 0: random pairs over the whole floor
            x0, y0, x1, y1 = fmap.bounds
            wpp = max(20.0, 0.5 * math.hypot(x1 - x0, y1 - y0) / ds)  # windows per random path, roughly
            need = math.ceil(2.0 * min_samples * n_reach / wpp)  # twice the coverage target
            rich = math.ceil(float(cfg.mean_windows_per_cell) * n_reach / wpp)
            # small maps get mean_windows_per_cell; large ones at most 200 paths more than `need`
            # (aimed rounds then fill their rooms far more cheaply than long random paths)
            count0 = int(min(max_paths, max(32, need, min(rich, need + 200))))
            places = [p.name for p in fmap.places]
            n_places = min(count0 // 4, 20 * len(places)) if len(places) >= 2 else 0
            n_rand = count0 - n_places
            w0 = workers if workers is not None else (1 if n_rand * 0.004 * wpp / 100 < 3.0 else None)
            # the first round on the roadmap, then again on one of each population clearance
            for r, clr in enumerate([None, *cfg.population_clearances_m]):
                pp = None if clr is None else {"clearance": float(clr)}
                tag = "" if clr is None else f"@{clr:g}m"
                s_rand = seed * 1000 + 100 * r  # places: s_rand + 999 on the roadmap, s_rand + 99 on the others
                s_places = s_rand + (999 if clr is None else 99)
                stage = "random" + tag
                try:
                    ts = time.perf_counter()
                    ps = generate_random_paths(fmap, n_rand, s_rand, workers=w0, progress=progress, prm_params=pp)
                    absorb(ps.paths, stage, time.perf_counter() - ts)
                    if n_places:
                        stage = "places" + tag
                        ts = time.perf_counter()
                        ps = generate_random_paths(fmap, n_places, s_places, areas=places, workers=1,
                                                   progress=progress, prm_params=pp)
                        absorb(ps.paths, stage, time.perf_counter() - ts)
                except (PRMError, PathError) as exc:
                    if clr is None:
                        raise
                    rounds.append({"kind": stage, "paths": 0, "skipped": str(exc)[:200]})
            # aimed rounds: short paths ending in the cells that still miss windows
            near = (1.5 * grid.cell_m, 4.0 * grid.cell_m + 1.0)
            fails = np.zeros(grid.n_cells, np.int64)
            tries = np.zeros(grid.n_cells, np.int64)  # aimed paths planned per target cell
            gains = np.zeros(grid.n_cells, np.int64)  # windows those rounds added to it
            for r in range(1, max_rounds):
                # a cell smooth paths (almost) never end in — aimed paths there keep failing, 3 in 4
                # or more — is not counted as reachable (reported as unplannable)
                dead = reachable & (counts < min_samples) & (fails >= 4) & (fails >= 3 * tries)
                if dead.any():
                    reachable &= ~dead
                    unplannable.extend(int(c) for c in np.flatnonzero(dead))
                deficit = np.where(reachable, np.maximum(0, min_samples - counts), 0)
                todo = np.flatnonzero(deficit > 0)
                if len(todo) == 0 or n_paths >= max_paths:
                    break
                # a path ending in a cell crosses its neighbours: aim at most one cell per 3 × 3 block
                todo = todo[thin_targets(grid, todo, deficit[todo])]
                # a path ending in a cell leaves ~ (cell side · sqrt(reachable share)) / δs windows there;
                # once a cell has been aimed at, use what its paths really left
                guess = np.maximum(2.0, 0.6 * grid.cell_m * np.sqrt(reach.fraction[todo]) / ds)
                seen = tries[todo] > 0
                per_visit = np.where(seen, np.maximum(0.5, gains[todo] / np.maximum(1, tries[todo])), guess)
                # paths aimed at one cell fill its neighbours too: allow 1, 2, 4, … paths per cell per round
                want = np.clip(np.ceil(deficit[todo] / per_visit).astype(int), 1, min(32, 2 ** (r - 1)))
                budget = max_paths - n_paths
                if want.sum() > budget:
                    want = np.maximum(1, (want * budget) // want.sum())
                    keep = np.cumsum(want) <= budget
                    todo, want = todo[keep], want[keep]
                rng = np.random.default_rng([seed, 1000 + r])
                pairs, owner = aimed_pairs(grid, reach, todo, want, rng, near_m=near)
                ts = time.perf_counter()
                planned = planner.plan(pairs)
                ok = np.array([p is not None for p in planned], bool)
                np.add.at(fails, owner[~ok], 1)
                np.add.at(tries, owner[ok], 1)
                before = counts[todo].copy()
                absorb([p for p in planned if p is not None], "aimed", time.perf_counter() - ts)
                gains[todo] += counts[todo] - before
    finally:
        planner.close()
    rec = WindowRecords.concat(parts, int(getattr(model, "latent", 5)))
    tc = time.perf_counter()
    modes = cluster_modes(rec, grid.n_cells, merge_rad=cfg.mode_merge_rad, min_windows=cfg.min_mode_windows,
                          min_fraction=cfg.min_mode_fraction)
    t_cluster = time.perf_counter() - tc
    class_counts = np.zeros((grid.n_cells, 3), np.int64)
    if len(rec.cell):
        np.add.at(class_counts, (rec.cell, rec.cls), 1)
    covered = reachable & (counts >= min_samples)
    uncovered = np.flatnonzero(reachable & ~covered)
    rc = counts[reachable]
    coverage = {
        "cells": int(grid.n_cells),
        "valid_cells": int(grid.valid.sum()),
        "reachable_cells": int(reachable.sum()),
        "covered_cells": int(covered.sum()),
        "covered_fraction": float(covered.sum() / max(1, reachable.sum())),
        "min_samples_per_cell": int(min_samples),
        "min_windows_reachable": int(rc.min()) if len(rc) else 0,
        "median_windows_reachable": float(np.median(rc)) if len(rc) else 0.0,
        "uncovered": [[int(a), int(b)] for a, b in zip(*grid.unflat(uncovered[:200]), strict=False)],
        "paths": int(n_paths),
        "failed_aimed_paths": int(planner.failed),
        "unplannable_cells": [[int(a), int(b)] for a, b in zip(*grid.unflat(np.asarray(unplannable, np.int64)), strict=False)],
        "windows": int(len(rec.cell)),
        "rounds": rounds,
    }
    meta = {
        "map_name": fmap.name,
        "map_source": map_source or fmap.name,
        "model_name": model_name(model),
        "window_n": int(getattr(model, "n", 12)),
        "window_stride": int(stride),
        "seed": int(seed),
        "settings": cfg.model_dump(),
        "build_s": round(time.perf_counter() - t0, 3),
        "paths_s": round(t_paths, 3),
        "classify_s": round(t_cls, 3),
        "cluster_s": round(t_cluster, 3),
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    return BehaviouralMap(grid=grid, map_hash=fmap.content_hash(), model_id=mid, modes=modes,
                          class_counts=class_counts, reach_fraction=reach.fraction, coverage=coverage, meta=meta)
