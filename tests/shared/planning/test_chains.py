"""Walking a shortest-path tree to its root for many points at once (shared/planning/chains.py)."""

from __future__ import annotations

import numpy as np

from shared.planning.chains import walk_to_goal

NODES = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [9.0, 9.0]])
GOAL, G = np.array([4.0, 0.0]), 5  # node 5 is the goal; node 4 was not reached by its Dijkstra
PRED = np.array([1, 2, 3, G, -9999, -9999])


def test_each_chain_runs_to_the_first_node_lookahead_away_or_the_goal_owner_by_owner() -> None:
    first = np.array([0, -1, 3, 4])  # point 1 sees no node
    pts = np.array([[-0.5, 0.0], [5.0, 5.0], [2.9, 0.0], [9.0, 8.5]])
    own, c = walk_to_goal(NODES, first, pts, PRED, G, GOAL, lookahead=2.0)
    assert own.tolist() == [0, 0, 0, 2, 2, 3, 3]
    assert c.tolist() == [[0, 0], [1, 0], [2, 0],  # 0.5, 1.5, then 2.5 m from the point: stop there
                          [3, 0], [4, 0],  # the goal itself ends a chain
                          [9, 9], [4, 0]]  # no predecessor: the goal, as the roadmap's walk always did  # fmt: skip


def test_no_point_with_a_node_gives_empty_chains() -> None:
    own, c = walk_to_goal(NODES, np.array([-1, -1]), np.zeros((2, 2)), PRED, G, GOAL, lookahead=3.0)
    assert len(own) == 0 and c.shape == (0, 2)
