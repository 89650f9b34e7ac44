"""One smooth path on a map's roadmap: the roadmap cached per (map, parameters, seed) (:func:`get_prm`), its
shortest path fitted into a collision-free G2 clothoid path (:func:`plan_on_roadmap`, :func:`plan_path`). Path
generation (:mod:`shared.planning.paths`) and the online route reference make their paths here."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from shared.maps.model import FloorMap
from shared.planning.fitting import FitRequest, FitStats, fit_collision_free_many
from shared.planning.prm import PRM, PRMError
from shared.planning.sampling import SampledPath


class PathError(ValueError):
    """A path cannot be produced; the message says why."""


# ---------------------------------------------------------------------- roadmap cache
_PRMS: dict[tuple[Any, ...], PRM] = {}


def roadmap_params(overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """The roadmap's build parameters: the ``prm`` settings, with ``overrides`` that are not None."""
    from shared.settings import get_settings

    c = get_settings().prm
    p = {
        "density": c.density_per_m2,
        "clearance": c.clearance_m,
        "k": c.k_neighbours,
        "max_edge": c.max_edge_m,
        "wall_penalty": c.wall_penalty,
        "comfort": c.comfort_m,
    }
    p.update({k: v for k, v in (overrides or {}).items() if v is not None})
    return p


def get_prm(fmap: FloorMap, seed: int | None = None, **params: Any) -> PRM:
    """Roadmap of ``fmap`` cached per (map hash, parameters, seed)."""
    from shared.settings import get_settings

    seed = get_settings().prm.seed if seed is None else int(seed)
    p = roadmap_params(params)
    key = (fmap.content_hash(), seed, *sorted(p.items()))
    prm = _PRMS.get(key)
    if prm is None:
        if len(_PRMS) >= 16:
            _PRMS.pop(next(iter(_PRMS)))
        prm = PRM.build(fmap, seed=seed, **p)
        _PRMS[key] = prm
    return prm


# ---------------------------------------------------------------------- single path
def plan_on_roadmap(prm: PRM, start: np.ndarray, goal: np.ndarray, theta0: float | None, theta1: float | None,
                    stats: FitStats, rng: np.random.Generator | None = None,
                    route: np.ndarray | None = None) -> SampledPath | None:
    """The G2 path along the roadmap's shortest path from start to goal (``route``: that path, already found)."""
    pts = prm.shortest_path(start, goal) if route is None else route
    return fit_routes(prm, [FitRequest(pts, theta0, theta1, rng, stats)])[0]


def fit_routes(prm: PRM, requests: Sequence[FitRequest]) -> list[SampledPath | None]:
    """Routes on the roadmap (each request's waypoints) fitted into collision-free G2 paths, all at once
    (:func:`~shared.planning.fitting.fit_collision_free_many`; the roadmap's clearance, ``paths.jitter_m`` for the
    requests that carry a generator)."""
    from shared.settings import get_settings

    return fit_collision_free_many(requests, prm.fmap, roadmap_clearance=prm.clearance,
                                   jitter=get_settings().paths.jitter_m)


def plan_path(
    fmap_or_prm: FloorMap | PRM,
    start: Any,
    goal: Any,
    *,
    theta0: float | None = None,
    theta1: float | None = None,
    seed: int | None = None,
) -> SampledPath:
    """Smooth collision-free path from start to goal (optionally leaving at heading theta0).

    Raises :class:`PathError` (with the roadmap's reason) when there is none.
    """
    prm = fmap_or_prm if isinstance(fmap_or_prm, PRM) else get_prm(fmap_or_prm, seed)
    st = FitStats()
    try:
        path = plan_on_roadmap(prm, np.asarray(start, float), np.asarray(goal, float), theta0, theta1, st)
    except PRMError as exc:
        raise PathError(str(exc)) from exc
    if path is None:
        raise PathError(f"no collision-free smooth path from {tuple(start)} to {tuple(goal)} ({st.reason})")
    return path
