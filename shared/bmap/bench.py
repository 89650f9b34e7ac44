"""Behavioural-map benchmark behind ``humanav bench bmap``: build time and coverage, route query latency.

Route queries go between random free points of the map's roadmap, with the roadmap and the
classifier cached as the API caches them; a warm-up query (reported as ``route_query_cold_ms``)
fills the caches first. Results are returned, never asserted.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from shared.bmap.build import build_behavioural_map
from shared.bmap.route_reference import RouteError, route_reference
from shared.maps.model import FloorMap


def bench_bmap(fmap: FloorMap, model: Any, *, model_name: str | None = None, seed: int = 0, workers: int | None = None,
               queries: int = 200, out: str | Path | None = None, progress: bool = False,
               map_source: str | None = None) -> dict[str, Any]:
    """Build the behavioural map of ``fmap`` with classifier ``model`` (saved to ``out`` if given), then time
    ``queries`` route queries with a fresh load of ``model_name`` (the API's thread settings)."""
    import numpy as np

    from shared.behaviour.classifier import load_model
    from shared.planning.paths import get_prm
    from shared.settings import get_settings

    t0 = time.perf_counter()
    bm = build_behavioural_map(fmap, model, seed=seed, workers=workers, progress=progress, map_source=map_source)
    build_s = time.perf_counter() - t0
    if out:
        bm.save(out)
    # route queries between random free points (roadmap and model cached, as in the API)
    qmodel = load_model(model_name, threads=get_settings().classifier.torch_threads)
    prm = get_prm(fmap)
    rng = np.random.default_rng(seed + 17)
    pts = prm.random_free_points(2 * queries + 2, rng)
    t = time.perf_counter()
    route_reference(bm, fmap, tuple(pts[-2]), tuple(pts[-1]), model=qmodel)  # warm-up (caches)
    cold_ms = (time.perf_counter() - t) * 1e3
    times: list[float] = []
    failed = 0
    cells: list[int] = []
    for i in range(queries):
        a, b = pts[2 * i], pts[2 * i + 1]
        t = time.perf_counter()
        try:
            rr = route_reference(bm, fmap, (float(a[0]), float(a[1])), (float(b[0]), float(b[1])), model=qmodel)
        except RouteError:
            failed += 1
            continue
        times.append((time.perf_counter() - t) * 1e3)
        cells.append(len(rr.route_cells))
    ms = np.asarray(times) if times else np.zeros(1)
    cov = bm.coverage
    return {
        "map": fmap.name,
        "build_s": round(build_s, 3),
        "paths": int(cov["paths"]),
        "windows": int(cov["windows"]),
        "cells": int(cov["cells"]),
        "valid_cells": int(cov["valid_cells"]),
        "reachable_cells": int(cov["reachable_cells"]),
        "covered_cells": int(cov["covered_cells"]),
        "covered_fraction": round(float(cov["covered_fraction"]), 4),
        "min_samples_per_cell": int(cov["min_samples_per_cell"]),
        "modes": bm.n_modes,
        "build_phases_s": {k: bm.meta.get(k) for k in ("paths_s", "classify_s", "cluster_s")},
        "route_queries": len(times),
        "route_failed": failed,
        "route_cells_mean": round(float(np.mean(cells)), 1) if cells else 0.0,
        "route_query_ms_p50": round(float(np.percentile(ms, 50)), 3),
        "route_query_ms_p99": round(float(np.percentile(ms, 99)), 3),
        "route_query_cold_ms": round(cold_ms, 3),
    }
