"""Collision-free fitting of many roadmap routes at once: each gets what it gets alone, the tests asked once."""

from __future__ import annotations

import numpy as np

from shared.maps.loading import load_map
from shared.planning.fitting import FitRequest, FitStats, fit_collision_free, fit_collision_free_many, shortcut, shortcut_many
from shared.planning.plan import get_prm

_FIELDS = ("s", "x", "y", "theta", "kappa")


def _routes(n: int) -> list[np.ndarray]:
    prm = get_prm(load_map("povo2Atrium"), 0)
    rng = np.random.default_rng(11)
    out = []
    while len(out) < n:
        a, b = prm.random_free_points(2, rng)
        if np.hypot(*(b - a)) > 4.0:
            out.append(prm.shortest_path(a, b))
    return out


def test_many_at_once_equals_each_alone() -> None:
    fmap = load_map("povo2Atrium")
    routes = _routes(40)
    through = np.array([[1.0, 1.0], [60.0, 60.0]])  # far out of the map: unrepairable
    polylines = [*routes, through, np.zeros((1, 2))]  # and one with too few waypoints
    reqs = [FitRequest(p, theta0=0.3 if i % 5 == 0 else None, rng=np.random.default_rng(i)) for i, p in enumerate(polylines)]
    many = fit_collision_free_many(reqs, fmap, jitter=0.15, max_repairs=6)
    assert len(many) == len(polylines)
    for i, (p, req, got) in enumerate(zip(polylines, reqs, many, strict=True)):
        st = FitStats()
        alone = fit_collision_free(p, fmap, theta0=req.theta0, rng=np.random.default_rng(i), stats=st, jitter=0.15,
                                   max_repairs=6)
        assert (got is None) == (alone is None), i
        assert (req.stats.reason, req.stats.repairs, req.stats.kappa_jump) == (st.reason, st.repairs, st.kappa_jump)
        if got is not None:
            assert all(np.array_equal(getattr(got, k), getattr(alone, k)) for k in _FIELDS), i
    assert reqs[-2].stats.reason == "collision" and many[-2] is None
    assert reqs[-1].stats.reason == "too_few_waypoints" and many[-1] is None
    assert any(r.stats.repairs > 0 for r in reqs[:-2]), "no route needed a repair: the repair rounds are untested"
    assert sum(m is not None for m in many) == 40


def test_shortcut_many_asks_each_test_once_per_step() -> None:
    rng = np.random.default_rng(4)
    polylines = [np.cumsum(rng.normal(size=(n, 2)), axis=0) for n in (2, 5, 9, 14)]
    calls = []

    def near(p0: np.ndarray, p1: np.ndarray) -> np.ndarray:  # a segment test: short segments only
        calls.append(len(p0))
        return np.hypot(*(p1 - p0).T) < 2.5

    def wide(p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
        calls.append(len(p0))
        return np.hypot(*(p1 - p0).T) < 1.5

    many = shortcut_many(polylines, near, ends=wide)
    batched = len(calls)
    calls.clear()
    alone = [shortcut(p, near, ends=wide) for p in polylines]
    assert [k.tolist() for k in many] == [k.tolist() for k in alone]
    assert all(k[0] == 0 and k[-1] == len(p) - 1 for k, p in zip(many, polylines, strict=True))
    assert batched < len(calls)  # shared calls, not one per polyline and step
