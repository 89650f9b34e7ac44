"""Walking a shortest-path tree towards its root for many points at once (the roadmap's goal headings,
:meth:`shared.planning.prm.PRM.goal_headings`): each point's chain of nodes, a step at a time for all of them."""

from __future__ import annotations

import numpy as np


def walk_to_goal(nodes: np.ndarray, first: np.ndarray, p: np.ndarray, pred: np.ndarray, goal_index: int,
                 goal: np.ndarray, lookahead: float) -> tuple[np.ndarray, np.ndarray]:
    """Each point ``p[r]`` with a first node ``first[r]`` (≥ 0; < 0 = none): the nodes of its shortest path to the
    goal — ``pred`` of the goal's Dijkstra, node ``goal_index`` is ``goal`` — from that one up to the first that is
    ``lookahead`` or more from the point, or the goal. Returns (owner r of each chain point, the points (M, 2)),
    owner by owner, each chain in order."""
    act = np.flatnonzero(first >= 0)
    v = first[act].astype(np.int64)
    p = p[act]
    q = nodes[v]
    owners, steps, chain = [act], [np.zeros(len(act), np.int64)], [q]
    live = (v != goal_index) & (np.hypot(q[:, 0] - p[:, 0], q[:, 1] - p[:, 1]) < lookahead)
    step = 0
    while live.any():
        step += 1
        li = np.flatnonzero(live)
        v[li] = nv = pred[v[li]].astype(np.int64)
        at_goal = (nv == goal_index) | (nv < 0)  # (< 0: no predecessor, the goal's Dijkstra did not reach it)
        nq = np.where(at_goal[:, None], goal[None, :], nodes[np.clip(nv, 0, len(nodes) - 1)])
        owners.append(act[li])
        steps.append(np.full(len(li), step, np.int64))
        chain.append(nq)
        live[li] = ~at_goal & (np.hypot(nq[:, 0] - p[li, 0], nq[:, 1] - p[li, 1]) < lookahead)
    own, st = np.concatenate(owners), np.concatenate(steps)
    order = np.lexsort((st, own))
    return own[order], np.concatenate(chain)[order]
