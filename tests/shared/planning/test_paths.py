"""Path generation: free-space samples, determinism across worker counts, cross protocol."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared.behaviour.windows import CLASSES
from shared.maps.model import FloorMap
from shared.planning.paths import (
    GenerationStats,
    PathError,
    cross_layout,
    generate_cross_paths,
    generate_random_paths,
    get_prm,
    plan_path,
)
from shared.planning.sampling import PathSet


def _sq(x0: float, y0: float) -> tuple[tuple[float, float], ...]:
    return ((x0, y0), (x0 + 8, y0), (x0 + 8, y0 + 8), (x0, y0 + 8), (x0, y0))


def cross_map() -> FloorMap:
    return FloorMap(
        name="cross",
        boundary=((0, 0), (20, 0), (20, 20), (0, 20), (0, 0)),
        obstacles=(_sq(0, 0), _sq(12, 0), _sq(12, 12), _sq(0, 12)),
    )


def _same(a: PathSet, b: PathSet) -> bool:
    return len(a) == len(b) and np.array_equal(a.labels, b.labels) and all(
        np.array_equal(p.x, q.x) and np.array_equal(p.theta, q.theta) for p, q in zip(a.paths, b.paths, strict=True)
    )


@pytest.fixture(scope="module")
def cross_set() -> PathSet:
    return generate_cross_paths(cross_map(), 48, seed=5, rotations=(0, 90, 180, 270), workers=1)


def test_every_sample_in_free_space(cross_set: PathSet) -> None:
    fmap = cross_map()
    rnd = generate_random_paths(fmap, 20, seed=2, workers=1)
    for ps in (cross_set, rnd):
        for p in ps.paths:
            assert fmap.contains(p.x, p.y).all()
            assert np.allclose(np.diff(p.s), 0.1)
            assert np.all(np.abs(np.diff(p.theta)) < 0.5)  # unwrapped, continuous
    assert (rnd.labels == -1).all()
    for p in rnd.paths:  # min pair distance honoured
        assert math.hypot(p.x[-1] - p.x[0], p.y[-1] - p.y[0]) >= 5.0 - 0.1


def test_cross_classes_balanced_with_the_right_geometry(cross_set: PathSet) -> None:
    counts = np.bincount(cross_set.labels, minlength=3)
    assert counts.tolist() == [16, 16, 16]
    expected = {"left": math.pi / 2, "right": -math.pi / 2, "straight": 0.0}
    for p, lab in zip(cross_set.paths, cross_set.labels, strict=True):
        turn = p.theta[-1] - p.theta[0]
        assert abs(turn - expected[CLASSES[lab]]) < math.radians(45)
        # chord geometry: left goals lie to the left of the start heading
        d = np.array([p.x[-1] - p.x[0], p.y[-1] - p.y[0]])
        h = np.array([math.cos(p.theta[0]), math.sin(p.theta[0])])
        cross = h[0] * d[1] - h[1] * d[0]
        if CLASSES[lab] == "left":
            assert cross > 0
        elif CLASSES[lab] == "right":
            assert cross < 0
    # rotations: starts are spread over the four arms
    starts = {(round(p.x[0] / 10), round(p.y[0] / 10)) for p in cross_set.paths}
    assert len(starts) == 4


def test_meta_records_config_seed_and_map_hash(cross_set: PathSet, tmp_path) -> None:
    m = cross_set.meta
    assert m["seed"] == 5 and m["protocol"] == "cross" and m["map_hash"] == cross_map().content_hash()
    assert m["prm"]["density"] == 4.0 and m["rotations"] == [0, 90, 180, 270]
    stats = GenerationStats.from_meta(m)
    assert stats.generated == 48 and stats.max_kappa_jump < 1e-6
    cross_set.save(tmp_path / "p.npz")
    back = PathSet.load(tmp_path / "p.npz")
    assert _same(back, cross_set)


@pytest.mark.slow  # a process pool
def test_same_seed_same_paths_any_worker_count() -> None:
    fmap = cross_map()
    a = generate_random_paths(fmap, 32, seed=11, workers=1)
    b = generate_random_paths(fmap, 32, seed=11, workers=2)  # spawn pool
    c = generate_random_paths(fmap, 32, seed=12, workers=1)
    assert b.meta["stats"]["workers"] == 2
    assert _same(a, b)
    assert not _same(a, c)


def test_random_pairs_from_places() -> None:
    from shared.maps.model import Place

    base = cross_map()
    fmap = FloorMap(name="cross", boundary=base.boundary, obstacles=base.obstacles,
                    places=(Place("south", 10, 2), Place("east", 18, 10)))
    ps = generate_random_paths(fmap, 6, seed=1, areas=["south", "east"], workers=1)
    for p in ps.paths:
        ends = {round(p.x[0]), round(p.x[-1])}
        assert min(abs(p.x[0] - 10) + abs(p.y[0] - 2), abs(p.x[0] - 18) + abs(p.y[0] - 10)) < 2.1
        assert len(ends) == 2


def test_plan_path_uses_cached_roadmap_and_honours_heading() -> None:
    fmap = cross_map()
    prm = get_prm(fmap, 0)
    assert get_prm(fmap, 0) is prm
    p = plan_path(fmap, (10, 1), (1, 10), theta0=math.pi / 2)
    assert p.theta[0] == pytest.approx(math.pi / 2)
    assert fmap.contains(p.x, p.y).all()
    assert math.hypot(p.x[0] - 10, p.y[0] - 1) < 1e-12
    assert math.hypot(p.x[-1] - 1, p.y[-1] - 10) < 0.1 + 1e-9
    q = plan_path(prm, (10, 1), (1, 10), theta0=math.pi / 2)
    assert np.array_equal(p.x, q.x)
    with pytest.raises(PathError, match="inside a wall"):
        plan_path(prm, (4, 4), (1, 10))


def test_cross_layout_rejects_non_cross_maps() -> None:
    lay = cross_layout(cross_map())
    assert (lay.lo, lay.hi) == (8.0, 12.0)
    room = FloorMap(name="room", boundary=((0, 0), (10, 0), (10, 10), (0, 10), (0, 0)),
                    obstacles=(((4, 0), (6, 0), (6, 2), (4, 2), (4, 0)),))
    with pytest.raises(PathError, match="not a cross"):
        cross_layout(room)
    with pytest.raises(PathError, match="multiples of 90"):
        generate_cross_paths(cross_map(), 3, rotations=(45,), workers=1)


@pytest.mark.parametrize("protocol", ["cross", "random"])
def test_a_chunk_routed_at_once_gives_each_path_it_would_get_alone(protocol: str) -> None:
    """Generation draws attempt 0 of a chunk's paths, routes all its pairs in one call and fits all its routes in
    one call: every path, label, reason and κ jump is the one the path gets drawing, routing and fitting alone."""
    from shared.planning.paths import _first_attempts, _Job, _one_path

    fmap = cross_map()
    prm = get_prm(fmap, 0)
    job = _Job(protocol=protocol, seed=3, count=24, min_dist=4.0, layout=cross_layout(fmap) if protocol == "cross" else None)
    idx = list(range(24))
    first = _first_attempts(prm, job, idx)
    for i in idx:
        (a, la, ra, ja), (b, lb, rb, jb) = _one_path(prm, job, i, first[i]), _one_path(prm, job, i)
        assert (la, ra, ja) == (lb, rb, jb)
        assert (a is None) == (b is None)
        if a is not None:
            assert all(np.array_equal(getattr(a, k), getattr(b, k)) for k in ("s", "x", "y", "theta", "kappa"))
