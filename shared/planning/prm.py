"""Probabilistic roadmap (PRM) over the free space of a :class:`~shared.maps.model.FloorMap`: one algorithm, the
roadmap built and queried (shortest paths, one or a batch; headings towards a goal; free points), in one class.

Nodes are drawn uniformly in the free space shrunk by a clearance (paper: 4 nodes per m²),
each node is joined to its k nearest neighbours (``scipy.spatial.cKDTree``) and every
edge is checked exactly, in one vectorised ``shapely.STRtree`` query, against the boundary
segments of the inflated free space: a segment whose endpoints are inside and that crosses
no boundary segment lies inside. Edge cost is its length times ``1 + wall_penalty·f`` where
f falls linearly from 1 on the inflated boundary to 0 at ``comfort_m`` further away, so
shortest paths keep off the walls like people do (``wall_penalty=0``: pure length).

Connected components come from ``scipy.sparse.csgraph`` and are numbered by size
(0 = largest). Queries attach start and goal to visible nearby nodes and run Dijkstra;
failures raise :class:`PRMError` naming the reason. Everything is deterministic for a seed.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
import shapely
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import cKDTree

from shared.maps.model import FloorMap
from shared.planning.chains import walk_to_goal
from shared.planning.free_space import FreeSpaceChecker, free_space_checker


class PRMError(ValueError):
    """A roadmap cannot be built or a query cannot be answered; the message says why."""


_APSP_MAX_NODES = 3000  # roadmaps up to this size keep a table of shortest paths, filled per source (≤ 100 MB)


@dataclass(eq=False)
class PRM:
    """A built roadmap. Use :meth:`build`; attributes are read-only by convention."""

    fmap: FloorMap
    nodes: np.ndarray  # (N, 2)
    edges: np.ndarray  # (E, 2) int, i < j
    edge_cost: np.ndarray  # (E,)
    components: np.ndarray  # (N,) component id per node, 0 = largest
    component_sizes: np.ndarray  # (C,) descending
    clearance: float
    density: float
    k: int
    seed: int
    max_edge: float
    wall_penalty: float
    comfort: float

    # ------------------------------------------------------------------ build
    @classmethod
    def build(
        cls,
        fmap: FloorMap,
        *,
        density: float | None = None,
        clearance: float | None = None,
        k: int | None = None,
        seed: int | None = 0,
        max_edge: float | None = None,
        wall_penalty: float | None = None,
        comfort: float | None = None,
    ) -> PRM:
        from shared.settings import get_settings

        cfg = get_settings().prm
        density = cfg.density_per_m2 if density is None else float(density)
        clearance = cfg.clearance_m if clearance is None else float(clearance)
        k = cfg.k_neighbours if k is None else int(k)
        seed = cfg.seed if seed is None else int(seed)
        max_edge = cfg.max_edge_m if max_edge is None else float(max_edge)
        wall_penalty = cfg.wall_penalty if wall_penalty is None else float(wall_penalty)
        comfort = cfg.comfort_m if comfort is None else float(comfort)
        if density <= 0 or k < 1 or clearance < 0 or max_edge <= 0:
            raise PRMError(f"invalid PRM parameters density={density} k={k} clearance={clearance} max_edge={max_edge}")

        chk = free_space_checker(fmap, clearance)
        area = float(chk.geom.area)
        if area <= 0:
            raise PRMError(
                f"map {fmap.name!r} has no free space left after inflating obstacles by {clearance} m"
            )
        n_target = max(2, int(round(density * area)))
        rng = np.random.default_rng(seed)
        x0, y0, x1, y1 = chk.geom.bounds
        box = max((x1 - x0) * (y1 - y0), 1e-12)
        chunks: list[np.ndarray] = []
        have = 0
        for _ in range(100):
            batch = int(1.15 * (n_target - have) * box / area) + 64
            pts = rng.uniform((x0, y0), (x1, y1), size=(batch, 2))
            pts = pts[chk.inside(pts[:, 0], pts[:, 1])]
            chunks.append(pts)
            have += len(pts)
            if have >= n_target:
                break
        nodes = np.concatenate(chunks)[:n_target]
        if len(nodes) < 2:
            raise PRMError(f"map {fmap.name!r}: could not sample roadmap nodes in free space")

        tree = cKDTree(nodes)
        kk = min(k + 1, len(nodes))
        dist, idx = tree.query(nodes, k=kk, distance_upper_bound=max_edge)
        ii = np.repeat(np.arange(len(nodes)), kk - 1)
        jj = idx[:, 1:].ravel()
        dd = dist[:, 1:].ravel()
        keep = np.isfinite(dd) & (jj < len(nodes))
        ii, jj = ii[keep], jj[keep]
        a, b = np.minimum(ii, jj), np.maximum(ii, jj)
        pairs = np.unique(np.stack([a, b], axis=1), axis=0)
        ok = chk.segments_clear(nodes[pairs[:, 0]], nodes[pairs[:, 1]])
        edges = pairs[ok]
        cost = cls._cost(chk, nodes[edges[:, 0]], nodes[edges[:, 1]], wall_penalty, comfort)

        n = len(nodes)
        g = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
        ncomp, labels = connected_components(g, directed=False)
        sizes = np.bincount(labels, minlength=ncomp)
        order = np.argsort(-sizes, kind="stable")
        rank = np.empty(ncomp, dtype=np.int64)
        rank[order] = np.arange(ncomp)
        return cls(
            fmap=fmap,
            nodes=nodes,
            edges=edges.astype(np.int64),
            edge_cost=cost,
            components=rank[labels],
            component_sizes=sizes[order],
            clearance=clearance,
            density=density,
            k=k,
            seed=seed,
            max_edge=max_edge,
            wall_penalty=wall_penalty,
            comfort=comfort,
        )

    @staticmethod
    def _cost(chk: FreeSpaceChecker, p0: np.ndarray, p1: np.ndarray, wall_penalty: float, comfort: float) -> np.ndarray:
        length = np.hypot(*(p1 - p0).T)
        if wall_penalty <= 0 or comfort <= 0 or len(p0) == 0:
            return length
        # clearance of an edge ≈ min over its ends and midpoint (edges are short)
        # nodes first (few), then edge midpoints; searches bounded by the comfort distance
        nodes, inv = np.unique(np.concatenate([p0, p1]), axis=0, return_inverse=True)
        dn = chk.distance(nodes, max_distance=comfort)[inv.ravel()]
        d = np.minimum(np.minimum(dn[: len(p0)], dn[len(p0) :]), chk.distance(0.5 * (p0 + p1), max_distance=comfort))
        f = np.clip(1.0 - d / comfort, 0.0, 1.0)
        return length * (1.0 + wall_penalty * f) + 1e-12

    # ------------------------------------------------------------------ properties
    @property
    def n_components(self) -> int:
        return len(self.component_sizes)

    def prepare_queries(self) -> None:  # before a fork pool starts: the workers inherit the lazy query geometry
        _ = self._sp_table, self.node_clearance, self._raw_checker  # (the shortest-path rows: filled where they are used)

    @cached_property
    def checker(self) -> FreeSpaceChecker:
        return free_space_checker(self.fmap, self.clearance)

    @cached_property
    def _raw_checker(self) -> FreeSpaceChecker:
        return free_space_checker(self.fmap, 0.0)

    @cached_property
    def _kdtree(self) -> cKDTree:
        return cKDTree(self.nodes)

    @cached_property
    def _largest_idx(self) -> np.ndarray:
        return np.flatnonzero(self.components == 0)

    @cached_property
    def _largest_tree(self) -> cKDTree:
        return cKDTree(self.nodes[self._largest_idx])

    @cached_property
    def node_clearance(self) -> np.ndarray:
        """Distance of every node to the inflated boundary."""
        return self.checker.distance(self.nodes)

    @cached_property
    def _sp_table(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, csr_matrix] | None:
        """Shortest paths between roadmap nodes for small roadmaps (else None): (distances, predecessors, which rows
        are filled, the graph), each source's row filled on first use by :meth:`_rows_from` — a query reads only its
        start's nodes' rows, so a generation process computes the rows its starts touch, not all N at start-up."""
        n = len(self.nodes)
        if n > _APSP_MAX_NODES:
            return None
        rows, cols, w = self._graph
        g = csr_matrix((w, (rows, cols)), shape=(n, n))
        return np.empty((n, n)), np.empty((n, n), dtype=np.int32), np.zeros(n, dtype=bool), g

    def _rows_from(self, src: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(distances, predecessors) with the rows of the nodes ``src`` filled (one Dijkstra call for those missing;
        each row is what an all-pairs run gives it)."""
        assert self._sp_table is not None
        dist, pred, have, g = self._sp_table
        need = src[~have[src]]
        if len(need):
            need = np.unique(need)
            d, p = dijkstra(g, directed=True, indices=need, return_predecessors=True)
            dist[need], pred[need] = d, p
            have[need] = True  # (after the rows: another thread reading them sees them whole)
        return dist, pred

    @cached_property
    def _graph(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        e = self.edges
        rows = np.concatenate([e[:, 0], e[:, 1]])
        cols = np.concatenate([e[:, 1], e[:, 0]])
        w = np.concatenate([self.edge_cost, self.edge_cost])
        return rows, cols, w

    def __getstate__(self) -> dict[str, Any]:
        return {k: v for k, v in self.__dict__.items() if not k.startswith("_") and k != "checker"}

    # ------------------------------------------------------------------ queries
    def _check_point(self, p: np.ndarray, what: str) -> None:
        if not np.all(np.isfinite(p)):
            raise PRMError(f"{what} {tuple(p)} is not a finite point")
        if self._raw_checker.inside(p[0], p[1]):
            return
        if not shapely.contains_xy(self.fmap.boundary_polygon, p[0], p[1]):
            b = tuple(round(v, 3) for v in self.fmap.bounds)
            raise PRMError(f"{what} ({p[0]:.3f}, {p[1]:.3f}) is outside the map {self.fmap.name!r} (bounds {b})")
        raise PRMError(f"{what} ({p[0]:.3f}, {p[1]:.3f}) is inside a wall or obstacle of map {self.fmap.name!r}")

    def _point_cost_factor(self, d: np.ndarray) -> np.ndarray:
        if self.wall_penalty <= 0 or self.comfort <= 0:
            return np.ones_like(d)
        return 1.0 + self.wall_penalty * np.clip(1.0 - d / self.comfort, 0.0, 1.0)

    def _attach_cost(self, p: np.ndarray, idx: np.ndarray, dp: float) -> np.ndarray:
        """Cost of the segments p → nodes[idx]: length × penalty at the nearer end to a wall
        (dp: clearance of p beyond the inflation, 0 when p is inside it)."""
        d = np.minimum(self.node_clearance[idx], dp)
        return np.hypot(*(self.nodes[idx] - p).T) * self._point_cost_factor(d) + 1e-12

    def _attach(self, p: np.ndarray, what: str, inflated: bool, dp: float) -> tuple[np.ndarray, np.ndarray]:
        """Visible roadmap nodes from p and the costs of the connecting segments."""
        chk = self.checker if inflated else self._raw_checker
        n = len(self.nodes)
        for kq, radius in ((min(16, n), 3.0 * self.max_edge), (min(96, n), np.inf)):
            d, idx = self._kdtree.query(p, k=kq, distance_upper_bound=radius)
            idx = np.atleast_1d(idx)[np.isfinite(np.atleast_1d(d))]
            if len(idx) == 0:
                continue
            q = self.nodes[idx]
            vis = chk.segments_clear(np.repeat(p[None], len(idx), 0), q)
            if not inflated:  # the segment may not enter walls; nodes are inside anyway
                vis &= chk.inside(q[:, 0], q[:, 1])
            if vis.any():
                idx = idx[vis]
                return idx, self._attach_cost(p, idx, dp)
        raise PRMError(
            f"{what} ({p[0]:.3f}, {p[1]:.3f}) cannot see any roadmap node (enclosed area, or too close to walls)"
        )

    def _attach_endpoint(self, p: np.ndarray, what: str) -> tuple[np.ndarray, np.ndarray, bool, float]:
        """A query end's visible nodes and segment costs, whether it lies in the inflated free space
        and its clearance beyond the inflation (0 outside it)."""
        inside = bool(self.checker.inside(np.array([p[0]]), np.array([p[1]]))[0])
        clear = float(self.checker.distance(p[None])[0]) if inside else 0.0
        idx, cost = self._attach(p, what, inside, clear)
        return idx, cost, inside, clear

    def _attach_pairs(self, S: np.ndarray, G: np.ndarray) -> list[tuple[tuple[Any, ...], tuple[Any, ...], bool]]:
        """Per (start, goal) row of S, G (P, 2), both ends in the map: :meth:`_attach_endpoint` of each and whether
        the direct segment is clear (the checker :meth:`shortest_path` uses), for all pairs in few geometry calls.
        Every test is per point or per segment, so a pair gets the same answers alone as in a batch."""
        P = len(S)
        ends = np.empty((2 * P, 2))
        ends[0::2], ends[1::2] = S, G
        ins = self.checker.inside(ends[:, 0], ends[:, 1])
        clear = np.zeros(2 * P)
        if ins.any():
            clear[ins] = self.checker.distance(ends[ins])
        kq = min(16, len(self.nodes))
        d, idx = self._kdtree.query(ends, k=kq, distance_upper_bound=3.0 * self.max_edge)
        d, idx = d.reshape(2 * P, kq), idx.reshape(2 * P, kq)
        cand = [idx[e][np.isfinite(d[e])] for e in range(2 * P)]
        both_in = ins[0::2] & ins[1::2]
        # an end's segments to its candidate nodes are tested in the free space it lies in (the roadmap's inflated
        # one, else the raw one, where the nodes must be inside too); the direct segment in the inflated space only
        # when both ends are in it
        p0: dict[bool, list[np.ndarray]] = {True: [], False: []}
        p1: dict[bool, list[np.ndarray]] = {True: [], False: []}
        where: list[tuple[bool, int, int]] = []  # per end: (inflated?, offset, count); then per pair its direct segment
        at = {True: 0, False: 0}
        for e in range(2 * P):
            inf = bool(ins[e])
            p0[inf].append(np.repeat(ends[e][None], len(cand[e]), 0))
            p1[inf].append(self.nodes[cand[e]])
            where.append((inf, at[inf], len(cand[e])))
            at[inf] += len(cand[e])
        for q in range(P):
            inf = bool(both_in[q])
            p0[inf].append(S[q][None])
            p1[inf].append(G[q][None])
            where.append((inf, at[inf], 1))
            at[inf] += 1
        ok = {inf: (self.checker if inf else self._raw_checker).segments_clear(np.concatenate(p0[inf]),
                                                                                  np.concatenate(p1[inf]))
              for inf in (True, False) if at[inf]}  # fmt: skip
        vis = [ok[f][o : o + c] if c else np.zeros(0, dtype=bool) for f, o, c in where[: 2 * P]]
        out_ends = [e for e in range(2 * P) if not ins[e] and len(cand[e])]
        if out_ends:  # the segment may not enter walls; nodes are inside anyway
            q = np.concatenate([self.nodes[cand[e]] for e in out_ends])
            inside = self._raw_checker.inside(q[:, 0], q[:, 1])
            o = 0
            for e in out_ends:
                vis[e] = vis[e] & inside[o : o + len(cand[e])]
                o += len(cand[e])
        seen = [cand[e][vis[e]] if len(cand[e]) else cand[e] for e in range(2 * P)]
        counts = [len(x) for x in seen]
        cost = self._attach_cost(np.repeat(ends, counts, axis=0), np.concatenate(seen), np.repeat(clear, counts))
        out: list[tuple[tuple[Any, ...], tuple[Any, ...], bool]] = []
        o = 0
        for q in range(P):
            pair = []
            for e, what in ((2 * q, "start"), (2 * q + 1, "goal")):
                if counts[e]:
                    pair.append((seen[e], cost[o : o + counts[e]], bool(ins[e]), float(clear[e])))
                else:  # the wider search of _attach
                    pair.append(self._attach_endpoint(ends[e], what))
                o += counts[e]
            f, od, _ = where[2 * P + q]
            out.append((pair[0], pair[1], bool(ok[f][od])))
        return out

    def _valid_ends(self, S: np.ndarray, G: np.ndarray) -> np.ndarray:
        """Per pair: both ends finite and in the map's free space (else :meth:`_check_point` says why)."""
        fin = np.isfinite(S).all(axis=1) & np.isfinite(G).all(axis=1)
        ok = fin.copy()
        if fin.any():
            xs, ys = np.concatenate([S[fin, 0], G[fin, 0]]), np.concatenate([S[fin, 1], G[fin, 1]])
            inside = self._raw_checker.inside(xs, ys)
            ok[fin] = inside[: fin.sum()] & inside[fin.sum() :]
        return ok

    def shortest_path(self, start: Any, goal: Any, *, return_nodes: bool = False) -> Any:
        """Waypoints (K,2) from start to goal along the roadmap (start and goal included).

        With ``return_nodes`` also returns the roadmap node indices of the interior waypoints.
        Raises :class:`PRMError` for a start/goal outside the map, in a wall, with no visible
        node, or in a different component from the other end.
        """
        s = np.asarray(start, float).reshape(2)
        g = np.asarray(goal, float).reshape(2)
        if not self._valid_ends(s[None], g[None])[0]:
            self._check_point(s, "start")  # raises the reason
            self._check_point(g, "goal")
        return self._route(s, g, self._attach_pairs(s[None], g[None])[0], return_nodes)

    def shortest_paths(self, starts: Any, goals: Any) -> list[np.ndarray | PRMError]:
        """:meth:`shortest_path` of each (start, goal) pair — the same waypoints, or the PRMError that query
        raises, in the list instead of raised — with the geometry of all pairs in few calls (path generation
        routes a chunk of pairs at once)."""
        S = np.asarray(starts, float).reshape(-1, 2)
        G = np.asarray(goals, float).reshape(-1, 2)
        out: list[Any] = [None] * len(S)  # every entry is set below: invalid ends always raise in _check_point
        valid = self._valid_ends(S, G)
        for q in np.flatnonzero(~valid):
            try:
                self._check_point(S[q], "start")
                self._check_point(G[q], "goal")
            except PRMError as exc:
                out[q] = exc
        vq = np.flatnonzero(valid)
        if len(vq):
            for q, att in zip(vq, self._attach_pairs(S[vq], G[vq]), strict=True):
                try:
                    out[q] = self._route(S[q], G[q], att, False)
                except PRMError as exc:
                    out[q] = exc
        return out

    def _route(self, s: np.ndarray, g: np.ndarray, attached: tuple[tuple[Any, ...], tuple[Any, ...], bool],
               return_nodes: bool) -> Any:  # fmt: skip
        """The rest of :meth:`shortest_path` once both ends are attached: the cheapest way through the roadmap
        (or the direct segment)."""
        (si, sc, s_in, ds_), (gi, gc, g_in, dg_), direct_clear = attached
        if self.n_components > 1 and len(np.intersect1d(self.components[si], self.components[gi])) == 0:
            raise PRMError(
                f"start ({s[0]:.3f}, {s[1]:.3f}) and goal ({g[0]:.3f}, {g[1]:.3f}) are in different "
                f"roadmap components (components {sorted(set(self.components[si].tolist()))} vs "
                f"{sorted(set(self.components[gi].tolist()))}); no path in map {self.fmap.name!r}"
            )
        direct = np.inf
        if direct_clear:
            dd = min(ds_, dg_)
            direct = float(np.hypot(*(g - s)) * self._point_cost_factor(np.array([dd]))[0])
        if self._sp_table is not None:
            dist, pred = self._rows_from(si)
            tot = sc[:, None] + dist[np.ix_(si, gi)] + gc[None, :]
            a, b = np.unravel_index(np.argmin(tot), tot.shape)
            if not np.isfinite(tot[a, b]) and not np.isfinite(direct):
                raise PRMError(f"no roadmap path from start {tuple(s)} to goal {tuple(g)}")
            if direct <= tot[a, b]:
                chain: list[int] = []
            else:
                src, v = int(si[a]), int(gi[b])
                chain = [v]
                while v != src:
                    v = int(pred[src, v])
                    chain.append(v)
                chain.reverse()
            pts = np.vstack([s[None], self.nodes[chain].reshape(-1, 2), g[None]])
            return (pts, np.array(chain, dtype=np.int64)) if return_nodes else pts
        n = len(self.nodes)
        S, G = n, n + 1
        rows, cols, w = self._graph
        extra_r = [np.full(len(si), S), si, gi, np.full(len(gi), G)]
        extra_c = [si, np.full(len(si), S), np.full(len(gi), G), gi]
        extra_w = [sc, sc, gc, gc]
        if np.isfinite(direct):
            extra_r += [np.array([S]), np.array([G])]
            extra_c += [np.array([G]), np.array([S])]
            extra_w += [np.array([direct]), np.array([direct])]
        graph = csr_matrix(
            (np.concatenate([w, *extra_w]), (np.concatenate([rows, *extra_r]), np.concatenate([cols, *extra_c]))),
            shape=(n + 2, n + 2),
        )
        dist, pred = dijkstra(graph, directed=True, indices=S, return_predecessors=True)
        if not np.isfinite(dist[G]):
            raise PRMError(f"no roadmap path from start {tuple(s)} to goal {tuple(g)}")
        chain = []
        v = pred[G]  # type: ignore[assignment]
        while v != S:
            chain.append(int(v))
            v = pred[v]
        chain.reverse()
        pts = np.vstack([s[None], self.nodes[chain].reshape(-1, 2), g[None]])
        return (pts, np.array(chain, dtype=np.int64)) if return_nodes else pts

    def goal_headings(self, goal: Any, points: Any, *, lookahead: float = 3.0) -> np.ndarray:
        """Direction of travel towards ``goal`` from each of ``points`` (N, 2), along the point's
        shortest roadmap path to the goal (one Dijkstra from the goal for all points), pulled
        taut: the heading to the farthest point of that path within ``lookahead`` metres that
        the point sees directly (the roadmap's own zig-zag does not count). NaN where a point is
        in a wall, sees no roadmap node or cannot reach the goal. Raises :class:`PRMError` for a
        goal outside the map or in a wall."""
        g = np.asarray(goal, float).reshape(2)
        pts = np.asarray(points, float).reshape(-1, 2)
        self._check_point(g, "goal")
        gi, gc, _, _ = self._attach_endpoint(g, "goal")
        n = len(self.nodes)
        G = n
        rows, cols, w = self._graph
        graph = csr_matrix(
            (np.concatenate([w, gc, gc]), (np.concatenate([rows, np.full(len(gi), G), gi]),
                                           np.concatenate([cols, gi, np.full(len(gi), G)]))),
            shape=(n + 1, n + 1),
        )
        dist, pred = dijkstra(graph, directed=True, indices=G, return_predecessors=True)
        out = np.full(len(pts), np.nan)
        ok = np.all(np.isfinite(pts), axis=1)
        ok[ok] = self._raw_checker.inside(pts[ok, 0], pts[ok, 1])
        q_idx = np.flatnonzero(ok)
        if len(q_idx) == 0:
            return out
        # attach every point to its visible nearby nodes at once (per-point search as the fallback)
        kq = min(16, n)
        dd, nn = self._kdtree.query(pts[q_idx], k=kq, distance_upper_bound=3.0 * self.max_edge)
        dd, nn = dd.reshape(len(q_idx), kq), nn.reshape(len(q_idx), kq)
        fin = np.isfinite(dd)
        rows, cols = np.nonzero(fin)
        vis = np.zeros_like(fin)
        if len(rows):
            a, b = pts[q_idx[rows]], self.nodes[nn[rows, cols]]
            vis[rows, cols] = self._raw_checker.segments_clear(a, b) & self._raw_checker.inside(b[:, 0], b[:, 1])
        factor = float(self._point_cost_factor(np.zeros(1))[0])  # a point outside the inflation: d = 0
        tot = np.where(vis, dd * factor + 1e-12 + dist[np.where(fin, nn, 0)], np.inf)
        first = np.full(len(q_idx), -1, np.int64)
        best = np.argmin(tot, axis=1)
        has = np.isfinite(tot[np.arange(len(q_idx)), best])
        first[has] = nn[np.flatnonzero(has), best[has]]
        for r in np.flatnonzero(~has):  # nothing visible among the nearest: the full search
            try:
                idx, cost = self._attach(pts[q_idx[r]], "point", False, 0.0)
            except PRMError:
                continue
            t = cost + dist[idx]
            jj = int(np.argmin(t))
            if np.isfinite(t[jj]):
                first[r] = int(idx[jj])
        # walk each point's shortest path towards the goal up to `lookahead` (all points a step at a time), then
        # pull it taut
        own, c = walk_to_goal(self.nodes, first, pts[q_idx], pred, G, g, lookahead)
        if not len(own):
            return out
        p0 = pts[q_idx[own]]
        seen = self._raw_checker.segments_clear(p0, c) & (np.hypot(*(c - p0).T) > 1e-6)
        far = np.full(len(q_idx), -1, np.int64)
        hit = np.flatnonzero(seen)
        np.maximum.at(far, own[hit], hit)  # the last visible chain point of each owner (chains are in order)
        done = far >= 0
        tgt = c[far[done]]
        src = pts[q_idx[done]]
        out[q_idx[done]] = np.arctan2(tgt[:, 1] - src[:, 1], tgt[:, 0] - src[:, 0])
        return out

    def random_free_points(self, n: int, rng: np.random.Generator, *, region: Any = None) -> np.ndarray:
        """n points uniformly in the inflated free space that see a node of the largest component.

        ``region`` (optional shapely geometry) restricts the draw to its intersection.
        """
        if region is None:
            geom = self.checker.geom
        else:
            cache = self.__dict__.setdefault("_regions", {})
            geom = cache.get(region)
            if geom is None:
                if len(cache) > 4096:
                    cache.clear()
                geom = self.checker.geom.intersection(region)
                shapely.prepare(geom)
                cache[region] = geom
        if geom.is_empty or geom.area <= 0:
            raise PRMError("random_free_points: the region has no inflated free space")
        x0, y0, x1, y1 = geom.bounds
        frac = max(geom.area / max((x1 - x0) * (y1 - y0), 1e-12), 1e-3)
        out: list[np.ndarray] = []
        have = 0
        lid = self._largest_idx
        lo = np.array([x0, y0])
        span = np.array([x1, y1]) - lo
        for _ in range(1000):
            m = int(1.3 * (n - have) / frac) + 8
            pts = lo + span * rng.random((m, 2))  # = rng.uniform((x0, y0), (x1, y1), (m, 2)), bit for bit
            pts = pts[shapely.contains_xy(geom, pts[:, 0], pts[:, 1])]
            if len(pts):
                _, j = self._largest_tree.query(pts, k=1)
                pts = pts[self.checker.segments_clear(pts, self.nodes[lid[j]])]
            out.append(pts)
            have += len(pts)
            if have >= n:
                return np.concatenate(out)[:n]
        raise PRMError("random_free_points: could not find points connected to the largest roadmap component")

    def summary(self) -> dict[str, Any]:
        return {
            "nodes": int(len(self.nodes)),
            "edges": int(len(self.edges)),
            "components": int(self.n_components),
            "largest_component": int(self.component_sizes[0]) if len(self.component_sizes) else 0,
            "density": self.density,
            "clearance": self.clearance,
            "k": self.k,
            "seed": self.seed,
        }
