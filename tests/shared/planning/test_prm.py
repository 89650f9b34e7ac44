"""Probabilistic roadmap: density, exact edge checks, components, determinism, clear errors."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import shapely

from shared.maps.model import FloorMap
from shared.planning.free_space import free_space_checker
from shared.planning.prm import PRM, PRMError


def _sq(x0: float, y0: float, s: float = 8.0) -> tuple[tuple[float, float], ...]:
    return ((x0, y0), (x0 + s, y0), (x0 + s, y0 + s), (x0, y0 + s), (x0, y0))


def cross_map() -> FloorMap:
    return FloorMap(
        name="cross",
        boundary=((0, 0), (20, 0), (20, 20), (0, 20), (0, 0)),
        obstacles=(_sq(0, 0), _sq(12, 0), _sq(12, 12), _sq(0, 12)),
    )


def two_rooms() -> FloorMap:
    """Two 5x5 rooms separated by a full-height wall: two components."""
    wall = ((5, 0), (6, 0), (6, 5), (5, 5), (5, 0))
    return FloorMap(name="rooms", boundary=((0, 0), (11, 0), (11, 5), (0, 5), (0, 0)), obstacles=(wall,))


@pytest.fixture(scope="module")
def prm() -> PRM:
    return PRM.build(cross_map(), seed=3)


def test_density_and_nodes_in_inflated_free_space(prm: PRM) -> None:
    chk = free_space_checker(prm.fmap, prm.clearance)
    assert len(prm.nodes) == pytest.approx(4.0 * chk.geom.area, abs=2)
    assert chk.inside(prm.nodes[:, 0], prm.nodes[:, 1]).all()


def test_edges_lie_in_inflated_free_space(prm: PRM) -> None:
    inflated = prm.fmap.inflated_free_space(prm.clearance)
    lines = shapely.linestrings(prm.nodes[prm.edges])
    assert shapely.covers(inflated.buffer(1e-9), lines).all()
    assert (prm.edges[:, 0] < prm.edges[:, 1]).all()
    lengths = np.hypot(*(prm.nodes[prm.edges[:, 1]] - prm.nodes[prm.edges[:, 0]]).T)
    assert lengths.max() <= prm.max_edge + 1e-9
    assert (prm.edge_cost >= lengths - 1e-9).all()  # wall penalty only adds


def test_edge_check_rejects_segments_crossing_corners() -> None:
    fmap = cross_map()
    chk = free_space_checker(fmap, 0.2)
    p0 = np.array([[10.0, 5.0], [10.0, 5.0]])
    p1 = np.array([[5.0, 10.0], [10.0, 15.0]])  # across the SW block corner / straight up
    assert chk.visible(p0, p1).tolist() == [False, True]


def test_deterministic_per_seed() -> None:
    a = PRM.build(cross_map(), seed=7)
    b = PRM.build(cross_map(), seed=7)
    c = PRM.build(cross_map(), seed=8)
    assert np.array_equal(a.nodes, b.nodes) and np.array_equal(a.edges, b.edges)
    assert not np.array_equal(a.nodes, c.nodes)
    assert np.array_equal(a.shortest_path((10, 1), (1, 10)), b.shortest_path((10, 1), (1, 10)))


def test_components_are_reported_largest_first() -> None:
    p = PRM.build(two_rooms(), seed=0)
    assert p.n_components == 2
    assert p.component_sizes[0] >= p.component_sizes[1]
    left = p.nodes[:, 0] < 5
    assert len(set(p.components[left].tolist())) == 1
    assert set(p.components[left].tolist()) != set(p.components[~left].tolist())
    # the connected cross is one component
    assert PRM.build(cross_map(), seed=0).n_components == 1


def test_shortest_path_connects_and_stays_free(prm: PRM) -> None:
    pts = prm.shortest_path((10, 1), (19, 10))
    assert np.allclose(pts[0], (10, 1)) and np.allclose(pts[-1], (19, 10))
    chk = free_space_checker(prm.fmap, 0.0)
    assert chk.visible(pts[:-1], pts[1:]).all()
    length = np.hypot(*np.diff(pts, axis=0).T).sum()
    assert 13.0 < length < 25.0
    # visible start/goal: direct segment
    assert len(prm.shortest_path((10, 2), (10, 18))) == 2


def test_large_roadmap_path_matches_small_roadmap_path(prm: PRM, monkeypatch: pytest.MonkeyPatch) -> None:
    """The all-pairs table and the per-query Dijkstra give the same route."""
    import shared.planning.prm as m

    a = prm.shortest_path((9, 1), (1, 9))
    q = PRM.build(cross_map(), seed=3)
    monkeypatch.setattr(m, "_APSP_MAX_NODES", 0)
    b = q.shortest_path((9, 1), (1, 9))
    assert np.allclose(a, b)


def test_shortest_path_rows_are_computed_for_the_starts_nodes_only_and_equal_all_pairs() -> None:
    """The table's rows are filled on first use (a generation process computes the rows its starts touch, not all
    N at start-up), each equal to an all-pairs Dijkstra's row."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    q = PRM.build(cross_map(), seed=3)
    q.shortest_path((9, 1), (1, 9))
    dist, pred, have, _ = q._sp_table  # noqa: SLF001 - the table itself
    n = len(q.nodes)
    assert 0 < have.sum() < n / 4  # the rows of the start's visible nodes
    rows, cols, w = q._graph  # noqa: SLF001
    d_all, p_all = dijkstra(csr_matrix((w, (rows, cols)), shape=(n, n)), directed=True, return_predecessors=True)
    assert np.array_equal(dist[have], d_all[have]) and np.array_equal(pred[have], p_all[have])
    before = have.sum()
    q.shortest_path((9, 1), (9, 19))  # the same start: no row more
    assert have.sum() == before


def test_shortest_paths_of_many_pairs_equal_each_query_alone_errors_included(prm: PRM) -> None:
    """Generation routes a chunk of pairs at once: each entry is the single query's waypoints, or its error."""
    rng = np.random.default_rng(4)
    pts = prm.random_free_points(40, rng)
    starts, goals = list(pts[:20]), list(pts[20:])
    starts += [(4, 4), (10, 1), (float("nan"), 1), (9.9, 0.05)]  # a wall, outside, not finite, off the inflation
    goals += [(10, 10), (10, -5), (10, 10), (1, 9.9)]
    out = prm.shortest_paths(starts, goals)
    assert len(out) == len(starts)
    for s, g, r in zip(starts, goals, out, strict=True):
        try:
            alone = prm.shortest_path(s, g)
        except PRMError as exc:
            assert isinstance(r, PRMError) and str(r) == str(exc)
        else:
            assert isinstance(r, np.ndarray) and np.array_equal(r, alone)
    assert sum(isinstance(r, PRMError) for r in out) == 3


@pytest.mark.parametrize(
    "start,goal,words",
    [
        ((4, 4), (10, 10), "inside a wall"),
        ((-3, 10), (10, 10), "outside the map"),
        ((10, 10), (30, 30), "goal"),
        ((float("nan"), 1), (10, 10), "finite"),
    ],
)
def test_query_errors_name_the_reason(prm: PRM, start: tuple, goal: tuple, words: str) -> None:
    with pytest.raises(PRMError, match=words):
        prm.shortest_path(start, goal)


def test_disconnected_start_and_goal() -> None:
    p = PRM.build(two_rooms(), seed=0)
    with pytest.raises(PRMError, match="different roadmap components"):
        p.shortest_path((2, 2), (9, 2))


def test_random_free_points_in_largest_component() -> None:
    p = PRM.build(two_rooms(), seed=0)
    pts = p.random_free_points(200, np.random.default_rng(1))
    assert pts.shape == (200, 2)
    assert free_space_checker(p.fmap, p.clearance).inside(pts[:, 0], pts[:, 1]).all()
    big_left = np.mean(p.nodes[p.components == 0][:, 0] < 5) > 0.5
    assert ((pts[:, 0] < 5) == big_left).all()
    again = p.random_free_points(200, np.random.default_rng(1))
    assert np.array_equal(pts, again)


def test_pickle_roundtrip(prm: PRM) -> None:
    q = pickle.loads(pickle.dumps(prm))
    assert np.array_equal(q.nodes, prm.nodes)
    assert np.allclose(q.shortest_path((10, 1), (1, 10)), prm.shortest_path((10, 1), (1, 10)))


def test_invalid_parameters() -> None:
    with pytest.raises(PRMError):
        PRM.build(cross_map(), density=0)
    with pytest.raises(PRMError, match="no free space"):
        PRM.build(cross_map(), clearance=5.0)


def test_goal_headings_point_along_the_way_to_the_goal(prm: PRM) -> None:
    goal = (10.0, 18.0)  # the north arm of the cross (free corridor x 8..12)
    pts = np.array([[3.0, 10.0],  # west arm: go east first
                    [10.0, 14.0],  # north arm below the goal: go north
                    [17.0, 10.0],  # east arm: go west
                    [10.0, 17.5],  # next to the goal: straight at it
                    [2.0, 2.0]])  # inside a wall block
    h = prm.goal_headings(goal, pts)
    assert abs(h[0]) < 0.5
    assert abs(h[1] - np.pi / 2) < 0.5
    assert abs(abs(h[2]) - np.pi) < 0.5
    assert h[3] == pytest.approx(np.pi / 2)
    assert np.isnan(h[4])
    with pytest.raises(PRMError, match="inside a wall"):
        prm.goal_headings((2.0, 2.0), pts)


def test_goal_headings_nan_when_the_goal_is_unreachable() -> None:
    rooms = PRM.build(two_rooms(), seed=1)
    h = rooms.goal_headings((8.5, 2.5), np.array([[2.0, 2.5], [9.5, 2.5]]))
    assert np.isnan(h[0]) and abs(abs(h[1]) - np.pi) < 0.6
