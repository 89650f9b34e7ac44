"""Planning benchmarks behind ``humanav bench paths`` and ``humanav bench prm`` (results returned, never asserted)."""

from __future__ import annotations

import os
import time
from typing import Any

from shared.maps.model import FloorMap
from shared.planning.free_space import clear_checker_cache
from shared.planning.path_sets import generate_paths
from shared.planning.prm import PRM


def bench_paths(fmap: FloorMap, protocol: str, count: int, seed: int, rotations: tuple[int, ...] = (0,),
                workers: int | None = None, progress: bool = False) -> dict[str, Any]:
    """Generate ``count`` paths of a resolved ``protocol`` with ``workers`` processes (default: every core):
    throughput (wall clock and CPU per path), collision-free fraction checked independently against the map,
    the largest curvature jump, drops. Raises PathError / PRMError."""
    from shared.planning.clothoid_spline import G2Spline  # noqa: F401 - import cost outside the timing

    fmap.free_space  # noqa: B018 - geometry outside the timing (it is part of loading the map)
    workers = workers or os.cpu_count() or 1
    t0 = time.perf_counter()
    ps = generate_paths(fmap, protocol, count, seed, rotations, workers, progress=progress)
    total = time.perf_counter() - t0
    st = ps.meta["stats"]
    ok = sum(bool(fmap.contains(sp.x, sp.y).all()) for sp in ps.paths)  # independent check
    max_jump = float(st["max_kappa_jump"])
    return {
        "paths_per_s": round(len(ps) / total, 1),  # wall clock, everything included
        "cpu_ms_per_path": round(1e3 * st["cpu_s"] / max(1, len(ps)), 3),  # load-independent cost
        "collision_free_fraction": ok / max(1, len(ps)),
        "max_kappa_jump": max_jump,
        "workers": st["workers"],
        "dropped": st["dropped"],
        "reasons": st["reasons"],
        "paths": len(ps),
        "total_s": round(total, 3),
        "first_pool_result_s": round(st["startup_s"], 3),
        "protocol": protocol,
        "map": fmap.name,
        "cpu_count": os.cpu_count(),
    }


def bench_prm(fmap: FloorMap, seed: int = 0, repeat: int = 3) -> dict[str, Any]:
    """Best of ``repeat`` roadmap builds (free-space inflation included), roadmap size, map geometry time.
    Raises PRMError."""
    t_geom = time.perf_counter()
    fmap.free_space  # noqa: B018
    t_geom = time.perf_counter() - t_geom
    best = float("inf")
    prm = None
    for _ in range(max(1, repeat)):
        clear_checker_cache()  # time the inflation too
        t = time.perf_counter()
        prm = PRM.build(fmap, seed=seed)
        best = min(best, time.perf_counter() - t)
    assert prm is not None
    return {
        "build_s": round(best, 4),
        "nodes": int(len(prm.nodes)),
        "edges": int(len(prm.edges)),
        "components": int(prm.n_components),
        "largest_component": int(prm.component_sizes[0]),
        "free_area_m2": round(fmap.free_area, 2),
        "map_geometry_s": round(t_geom, 4),
        "map": fmap.name,
    }
