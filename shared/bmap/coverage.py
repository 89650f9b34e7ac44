"""Coverage: which cells synthetic paths can reach, and where the aimed rounds send them.

A :class:`~shared.bmap.grid.SquareGrid` over the map (``settings.bmap.cell_m``); cells with less
free area than ``min_free_fraction`` are excluded. A valid cell is *reachable* when at least
``reachable_min_fraction`` of it lies in the free space shrunk by the roadmap clearance and a
random point there sees a node of the largest roadmap component (the only places synthetic paths
go). Coverage is measured over reachable cells. The aimed rounds of the build target the reachable
cells that still miss windows, at most one per 3 × 3 block per round (:func:`thin_targets`), with
goals inside the cell and starts in a reachable cell 1.5–5 cells away (:func:`aimed_pairs`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely

from shared.bmap.grid import SquareGrid
from shared.maps.model import FloorMap

__all__ = ["Reachability", "aimed_pairs", "reachability", "reachable_fraction", "thin_targets"]


@dataclass
class Reachability:
    """Which cells synthetic paths can reach, and known-good points inside each of them."""

    fraction: np.ndarray  # (n_cells,) reachable share of each cell's area
    reachable: np.ndarray  # (n_cells,) bool
    points: dict[int, np.ndarray]  # cell -> (k, 2) points that see a node of the largest roadmap component


def reachability(grid: SquareGrid, prm: Any, *, min_fraction: float, seed: int = 0, candidates: int = 24) -> Reachability:
    """A valid cell is reachable when at least ``min_fraction`` of it lies in the roadmap's
    inflated free space and one of ``candidates`` random points there sees a node of the
    largest roadmap component (what :meth:`shared.planning.prm.PRM.random_free_points` demands)."""
    geom = prm.checker.geom
    n = grid.n_cells
    x0 = grid.origin_x + (np.arange(n) % grid.nx) * grid.cell_m
    y0 = grid.origin_y + (np.arange(n) // grid.nx) * grid.cell_m
    boxes = shapely.box(x0, y0, x0 + grid.cell_m, y0 + grid.cell_m)
    tree = shapely.STRtree(boxes)
    hit = np.unique(tree.query(shapely.get_parts(geom), predicate="intersects")[1])
    hit = hit[grid.valid[hit]]
    frac = np.zeros(n)
    pieces = shapely.intersection(boxes[hit], geom) if len(hit) else np.zeros(0, object)
    if len(hit):
        frac[hit] = np.clip(shapely.area(pieces) / grid.cell_m**2, 0.0, 1.0)
    ok = frac[hit] >= max(min_fraction, 1e-9)
    hit, pieces = hit[ok], pieces[ok]
    points: dict[int, np.ndarray] = {}
    if len(hit):
        shapely.prepare(pieces)
        rng = np.random.default_rng([seed, 7])
        k = candidates
        px = x0[hit][:, None] + rng.uniform(0, grid.cell_m, (len(hit), k))
        py = y0[hit][:, None] + rng.uniform(0, grid.cell_m, (len(hit), k))
        inside = shapely.contains_xy(np.repeat(pieces[:, None], k, axis=1), px, py)
        ci, cj = np.nonzero(inside)
        pts = np.column_stack([px[ci, cj], py[ci, cj]])
        lid = np.flatnonzero(prm.components == 0)
        from scipy.spatial import cKDTree

        _, j = cKDTree(prm.nodes[lid]).query(pts, k=1)
        vis = prm.checker.segments_clear(pts, prm.nodes[lid[j]]) if len(pts) else np.zeros(0, bool)
        for row in np.unique(ci[vis]):
            points[int(hit[row])] = pts[vis & (ci == row)]
    reachable = np.zeros(n, bool)
    reachable[list(points)] = True
    return Reachability(frac, reachable, points)


def reachable_fraction(fmap: FloorMap, grid: SquareGrid, prm: Any) -> np.ndarray:
    """Per cell, the share of its area in the roadmap's inflated free space (valid cells only)."""
    return reachability(grid, prm, min_fraction=0.0).fraction


def aimed_pairs(
    grid: SquareGrid, reach: Reachability, targets: np.ndarray, want: np.ndarray, rng: np.random.Generator,
    *, near_m: tuple[float, float],
) -> tuple[np.ndarray, np.ndarray]:
    """(k, 4) start/goal pairs and the target cell of each: goals at known-good points of the
    target cells (``want`` each), starts in reachable cells ``near_m`` metres away (anywhere
    reachable if none is)."""
    from scipy.spatial import cKDTree

    cells = np.flatnonzero(reach.reachable)
    centres = grid.center(cells)
    tree = cKDTree(centres)
    rows = []
    owner: list[int] = []
    lo, hi = near_m
    for c, k in zip(targets, want, strict=False):
        gp = reach.points[int(c)]
        goals = gp[rng.integers(0, len(gp), int(k))]
        centre = grid.center(int(c))
        near = np.asarray(tree.query_ball_point(centre, hi), dtype=np.int64)
        if len(near):
            d = np.hypot(*(centres[near] - centre).T)
            ring = near[d >= lo]
            near = ring if len(ring) else near
        if len(near) == 0:
            near = np.arange(len(cells))
        for goal, sc in zip(goals, cells[near[rng.integers(0, len(near), int(k))]], strict=False):
            sp = reach.points[int(sc)]
            start = sp[rng.integers(0, len(sp))]
            rows.append((start[0], start[1], goal[0], goal[1]))
            owner.append(int(c))
    return np.asarray(rows, float).reshape(-1, 4), np.asarray(owner, np.int64)


def thin_targets(grid: SquareGrid, cells: np.ndarray, priority: np.ndarray) -> np.ndarray:
    """Mask of ``cells`` kept greedily (highest priority first) so that no two kept cells are
    neighbours (Chebyshev distance 1)."""
    ix, iy = grid.unflat(cells)
    blocked = np.zeros((grid.ny + 2, grid.nx + 2), bool)
    keep = np.zeros(len(cells), bool)
    for i in np.argsort(-priority, kind="stable"):
        x, y = int(ix[i]) + 1, int(iy[i]) + 1
        if blocked[y, x]:
            continue
        keep[i] = True
        blocked[y - 1 : y + 2, x - 1 : x + 2] = True
    return keep
